use super::{SamplingError, check_finite};
use crate::voxel::{VoxelTable, pack, voxel_of};

/// The neighbours of each centre: `k` point indices per centre, row after row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Neighbourhoods {
    pub k: usize,
    /// `centres x k` indices into the queried points.
    pub indices: Vec<u32>,
    /// How many of each row's indices are real hits; the rest repeat the row's first hit.
    pub hits: Vec<u32>,
}

impl Neighbourhoods {
    pub fn len(&self) -> usize {
        self.hits.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hits.is_empty()
    }

    /// Centre `c`'s `k` neighbour indices.
    pub fn row(&self, c: usize) -> &[u32] {
        &self.indices[c * self.k..(c + 1) * self.k]
    }
}

/// For each centre, the first `k` points (lowest indices) within `radius` (inclusive), padded
/// with the first hit when there are fewer: the paper's "prioritized by order in the passed
/// in list, not proximity", which is what torch_cluster's CUDA `radius` does, and the padding of
/// the original PointNet++ `query_ball_point`.
///
/// Points are bucketed into a voxel grid of cell size `radius`, so each centre scans only the
/// 27 cells around it. Within a cell the indices are ascending, so a cell's scan stops at its
/// `k`-th hit: its later points cannot be among the first `k` overall.
pub fn radius_query(
    points: &[[f32; 3]],
    centres: &[[f32; 3]],
    radius: f32,
    k: usize,
) -> Result<Neighbourhoods, SamplingError> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(SamplingError::BadRadius(radius));
    }
    if k == 0 {
        return Err(SamplingError::ZeroNeighbours);
    }
    check_finite(points)?;
    check_finite(centres)?;
    // A cell a hair larger than the radius keeps every hit within the 27 cells around its
    // centre even when rounding puts a hit exactly one radius away across two cell borders.
    let grid = CellGrid::build(points, radius * (1.0 + 1e-4))?;
    let r2 = radius * radius;
    let mut indices = Vec::with_capacity(centres.len() * k);
    let mut hits_per_row = Vec::with_capacity(centres.len());
    let mut hits: Vec<u32> = Vec::with_capacity(27 * k);
    for (c, centre) in centres.iter().enumerate() {
        hits.clear();
        // A centre off the grid has no point within one cell of it.
        if let Some(cell) = voxel_of(centre, grid.inverse) {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(key) = pack([cell[0] + dx, cell[1] + dy, cell[2] + dz]) else {
                            continue;
                        };
                        let Some(id) = grid.table.get(key) else { continue };
                        let mut found = 0;
                        for &i in grid.members(id) {
                            let p = points[i as usize];
                            let (ex, ey, ez) = (p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]);
                            if ex * ex + ey * ey + ez * ez <= r2 {
                                hits.push(i);
                                found += 1;
                                if found == k {
                                    break;
                                }
                            }
                        }
                    }
                }
            }
        }
        if hits.is_empty() {
            return Err(SamplingError::IsolatedCentre { index: c, radius });
        }
        if hits.len() > k {
            hits.select_nth_unstable(k - 1);
            hits.truncate(k);
        }
        hits.sort_unstable();
        hits_per_row.push(hits.len() as u32);
        indices.extend_from_slice(&hits);
        indices.extend(std::iter::repeat_n(hits[0], k - hits.len()));
    }
    Ok(Neighbourhoods {
        k,
        indices,
        hits: hits_per_row,
    })
}

/// Points bucketed by voxel, with each cell's indices ascending, stored contiguously.
#[derive(Debug)]
struct CellGrid {
    inverse: f32,
    table: VoxelTable,
    starts: Vec<u32>,
    members: Vec<u32>,
}

impl CellGrid {
    fn build(points: &[[f32; 3]], cell: f32) -> Result<Self, SamplingError> {
        let inverse = 1.0 / cell;
        let mut table = VoxelTable::with_capacity(points.len());
        let mut cell_of = Vec::with_capacity(points.len());
        let mut counts: Vec<u32> = Vec::new();
        for (index, p) in points.iter().enumerate() {
            let key = voxel_of(p, inverse)
                .and_then(pack)
                .ok_or(SamplingError::OutOfGrid { index, cell })?;
            let (id, inserted) = table.get_or_insert(key, counts.len() as u32);
            if inserted {
                counts.push(0);
            }
            counts[id as usize] += 1;
            cell_of.push(id);
        }
        // Counting sort by cell; filling in index order keeps each cell ascending.
        let mut starts = Vec::with_capacity(counts.len() + 1);
        let mut total = 0u32;
        starts.push(0);
        for c in &counts {
            total += c;
            starts.push(total);
        }
        let mut next: Vec<u32> = starts[..counts.len()].to_vec();
        let mut members = vec![0u32; points.len()];
        for (i, &id) in cell_of.iter().enumerate() {
            members[next[id as usize] as usize] = i as u32;
            next[id as usize] += 1;
        }
        Ok(Self {
            inverse,
            table,
            starts,
            members,
        })
    }

    fn members(&self, id: u32) -> &[u32] {
        &self.members[self.starts[id as usize] as usize..self.starts[id as usize + 1] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The definition, by brute force.
    fn brute_force(points: &[[f32; 3]], centre: [f32; 3], radius: f32, k: usize) -> Vec<u32> {
        let r2 = radius * radius;
        points
            .iter()
            .enumerate()
            .filter(|(_, p)| {
                let (ex, ey, ez) = (p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]);
                ex * ex + ey * ey + ez * ez <= r2
            })
            .map(|(i, _)| i as u32)
            .take(k)
            .collect()
    }

    proptest! {
        #[test]
        fn first_k_within_radius_in_list_order(
            points in prop::collection::vec(prop::array::uniform3(-0.3f32..0.3), 1..500),
            radius in 0.02f32..0.3,
            k in 1usize..40,
        ) {
            // Centres are points of the cloud, as in set abstraction, so none is isolated.
            let centres: Vec<[f32; 3]> = points.iter().step_by(3).copied().collect();
            let n = radius_query(&points, &centres, radius, k).unwrap();
            prop_assert_eq!(n.len(), centres.len());
            for (c, centre) in centres.iter().enumerate() {
                let expected = brute_force(&points, *centre, radius, k);
                let row = n.row(c);
                prop_assert_eq!(n.hits[c] as usize, expected.len());
                prop_assert_eq!(&row[..expected.len()], &expected[..]);
                prop_assert!(row[expected.len()..].iter().all(|&i| i == expected[0]));
                for &i in row {
                    let p = points[i as usize];
                    let d2 = (0..3).map(|a| (p[a] - centre[a]).powi(2)).sum::<f32>();
                    prop_assert!(d2 <= radius * radius * (1.0 + 1e-5));
                }
            }
        }
    }

    #[test]
    fn pads_with_the_first_hit_and_reports_isolated_centres() {
        let points = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.01, 0.0, 0.0]];
        let n = radius_query(&points, &[[0.0, 0.0, 0.0]], 0.05, 4).unwrap();
        assert_eq!(n.row(0), &[0, 2, 0, 0]);
        assert_eq!(n.hits, vec![2]);
        assert_eq!(
            radius_query(&points, &[[2.0, 2.0, 2.0]], 0.05, 4),
            Err(SamplingError::IsolatedCentre {
                index: 0,
                radius: 0.05
            })
        );
        assert_eq!(
            radius_query(&points, &[[0.0; 3]], 0.0, 4),
            Err(SamplingError::BadRadius(0.0))
        );
        assert_eq!(
            radius_query(&points, &[[0.0; 3]], 0.1, 0),
            Err(SamplingError::ZeroNeighbours)
        );
    }

    #[test]
    fn list_order_beats_proximity() {
        // The nearest point is last in the list; with k = 2 the two earlier ones win.
        let points = [[0.04, 0.0, 0.0], [0.0, 0.045, 0.0], [0.0, 0.0, 0.001]];
        let n = radius_query(&points, &[[0.0, 0.0, 0.0]], 0.05, 2).unwrap();
        assert_eq!(n.row(0), &[0, 1]);
    }
}
