use super::{CloudError, PointCloud};
use crate::rng::Rng;
use crate::voxel::{VOXEL_INDEX_LIMIT, VoxelReservoir, key_of};

/// Indices of one uniformly random point per occupied voxel, in order of each voxel's first
/// point.
///
/// A voxel is `floor(p * (1 / voxel))` per axis. One pass over the points with one table
/// probe each (a one-item reservoir per voxel), so the cost is linear in the number of points.
pub fn grid_pool_indices(positions: &[[f32; 3]], voxel: f32, rng: &mut Rng) -> Result<Vec<u32>, CloudError> {
    let inverse = checked_inverse(voxel)?;
    let mut reservoir = VoxelReservoir::with_capacity(positions.len() / 4);
    for (i, p) in positions.iter().enumerate() {
        reservoir.offer(voxel_key(p, inverse, voxel, i)?, i as u32, rng);
    }
    Ok(reservoir.chosen)
}

/// `1 / voxel`, if the voxel size is usable.
pub(crate) fn checked_inverse(voxel: f32) -> Result<f32, CloudError> {
    if voxel.is_finite() && voxel > 0.0 {
        Ok(1.0 / voxel)
    } else {
        Err(CloudError::BadVoxel(voxel))
    }
}

/// The packed voxel of point `index`, or why it has none.
#[inline]
pub(crate) fn voxel_key(p: &[f32; 3], inverse: f32, voxel: f32, index: usize) -> Result<u64, CloudError> {
    key_of(p, inverse).ok_or_else(|| {
        if p.iter().all(|v| v.is_finite()) {
            CloudError::OutOfGrid {
                index,
                voxel,
                limit_m: VOXEL_INDEX_LIMIT as f32 * voxel,
            }
        } else {
            CloudError::NotFinite { index }
        }
    })
}

/// The cloud pooled to one random point per voxel (see [`grid_pool_indices`]).
pub fn grid_pool(cloud: &PointCloud, voxel: f32, rng: &mut Rng) -> Result<PointCloud, CloudError> {
    let kept = grid_pool_indices(cloud.positions(), voxel, rng)?;
    Ok(cloud.select(&kept))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use proptest::prelude::*;
    use std::collections::{HashMap, HashSet};

    fn cell(p: &[f32; 3], voxel: f32) -> [i64; 3] {
        let inv = 1.0 / voxel;
        p.map(|v| (v * inv).floor() as i64)
    }

    proptest! {
        #[test]
        fn one_input_point_per_occupied_voxel(
            points in prop::collection::vec(prop::array::uniform3(-0.3f32..0.3), 0..400),
            voxel in 0.01f32..0.2,
            seed in any::<u64>(),
        ) {
            let kept = grid_pool_indices(&points, voxel, &mut Rng::seed_from_u64(seed)).unwrap();
            let occupied: HashSet<[i64; 3]> = points.iter().map(|p| cell(p, voxel)).collect();
            let kept_cells: Vec<[i64; 3]> = kept.iter().map(|&i| cell(&points[i as usize], voxel)).collect();
            let distinct: HashSet<[i64; 3]> = kept_cells.iter().copied().collect();
            prop_assert_eq!(kept.len(), occupied.len());
            prop_assert_eq!(distinct, occupied);
            prop_assert!(kept.iter().all(|&i| (i as usize) < points.len()));
        }
    }

    #[test]
    fn choice_within_a_voxel_is_uniform_and_seeded() {
        // Four points in one voxel, one in another: each of the four must be kept about a
        // quarter of the time, and the same seed must keep the same one.
        let points = [
            [0.001, 0.0, 0.0],
            [0.002, 0.0, 0.0],
            [0.003, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.004, 0.0, 0.0],
        ];
        let mut counts: HashMap<u32, u32> = HashMap::new();
        for seed in 0..8000 {
            let kept = grid_pool_indices(&points, 0.01, &mut Rng::seed_from_u64(seed)).unwrap();
            assert_eq!(kept.len(), 2);
            assert_eq!(
                kept[1], 3,
                "the lone voxel keeps its only point, in first-seen order"
            );
            *counts.entry(kept[0]).or_default() += 1;
        }
        for i in [0, 1, 2, 4] {
            let c = counts[&i];
            assert!((1800..2200).contains(&c), "point {i} kept {c} of 8000 times");
        }
        let a = grid_pool_indices(&points, 0.01, &mut Rng::seed_from_u64(5)).unwrap();
        let b = grid_pool_indices(&points, 0.01, &mut Rng::seed_from_u64(5)).unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn refuses_bad_voxels_and_points() {
        let mut rng = Rng::seed_from_u64(0);
        assert_eq!(
            grid_pool_indices(&[[0.0; 3]], 0.0, &mut rng),
            Err(CloudError::BadVoxel(0.0))
        );
        assert!(
            matches!(grid_pool_indices(&[[0.0; 3]], f32::NAN, &mut rng), Err(CloudError::BadVoxel(v)) if v.is_nan())
        );
        assert_eq!(
            grid_pool_indices(&[[0.0; 3], [f32::NAN, 0.0, 0.0]], 0.01, &mut rng),
            Err(CloudError::NotFinite { index: 1 })
        );
        assert!(matches!(
            grid_pool_indices(&[[1e6, 0.0, 0.0]], 0.01, &mut rng),
            Err(CloudError::OutOfGrid { index: 0, .. })
        ));
        assert_eq!(grid_pool_indices(&[], 0.01, &mut rng), Ok(vec![]));
    }
}
