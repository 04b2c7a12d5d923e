use super::{SamplingError, check_finite};
use crate::voxel::{VoxelTable, pack, voxel_of};

/// The neighbours of each centre: `k` point indices per centre, row after row. A row holds
/// the centre's hits with the lowest index first and the rest in no set order (set
/// abstraction sums over them), then copies of the lowest as padding.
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
    // Each of the 27 cells contributes at most k hits; one spare slot takes the write that
    // the branch-free loop below makes before it knows whether the point is a hit.
    let mut buffer = vec![0u32; 27 * k + 1];
    // The 27 neighbour cells of each occupied cell, looked up once: centres outnumber the
    // cells they fall in several times over.
    let mut neighbours_of: Vec<Option<Box<[u32; 27]>>> = vec![None; grid.cell_count()];
    for (c, centre) in centres.iter().enumerate() {
        let mut len = 0usize;
        // A centre off the grid has no point within one cell of it.
        if let Some(cell) = voxel_of(centre, grid.inverse) {
            let computed;
            let neighbours: &[u32; 27] = match grid.cell_id(cell) {
                Some(own) => {
                    neighbours_of[own as usize].get_or_insert_with(|| Box::new(grid.neighbour_ids(cell)))
                }
                None => {
                    computed = grid.neighbour_ids(cell);
                    &computed
                }
            };
            // Squared distances from the centre to its cell's faces: a neighbour cell whose
            // nearest point is beyond the radius is skipped (a corner cell is out of reach
            // about half the time).
            let gaps: [[f32; 3]; 3] = std::array::from_fn(|a| {
                let low = cell[a] as f32 * grid.cell;
                let to_low = (centre[a] - low).max(0.0);
                let to_high = (low + grid.cell - centre[a]).max(0.0);
                [to_low * to_low, 0.0, to_high * to_high]
            });
            for (offset, &id) in neighbours.iter().enumerate() {
                if id == NO_CELL || gaps[0][offset / 9] + gaps[1][offset / 3 % 3] + gaps[2][offset % 3] > r2 {
                    continue;
                }
                let (members, member_points) = grid.members(id);
                let cell_start = len;
                // Whether a candidate is a hit is close to a coin toss near the sphere's
                // surface, so a branch would often be mispredicted: write every index, and
                // keep it only if it is a hit.
                for (&i, p) in members.iter().zip(member_points) {
                    let (ex, ey, ez) = (p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]);
                    buffer[len] = i;
                    len += usize::from(ex * ex + ey * ey + ez * ez <= r2);
                    if len - cell_start == k {
                        break;
                    }
                }
            }
        }
        let hits = &mut buffer[..len];
        if hits.is_empty() {
            return Err(SamplingError::IsolatedCentre { index: c, radius });
        }
        // Set abstraction sums over a neighbourhood, so only which points are in it matters;
        // a selection finds the k lowest indices without sorting them all. The lowest goes
        // first: it is the padding.
        let kept = hits.len().min(k);
        if hits.len() > k {
            hits.select_nth_unstable(k - 1);
        }
        let hits = &mut hits[..kept];
        let lowest = (0..kept).min_by_key(|&i| hits[i]).unwrap_or(0);
        hits.swap(0, lowest);
        hits_per_row.push(kept as u32);
        indices.extend_from_slice(hits);
        indices.extend(std::iter::repeat_n(hits[0], k - kept));
    }
    Ok(Neighbourhoods {
        k,
        indices,
        hits: hits_per_row,
    })
}

/// Marks an empty neighbour cell.
const NO_CELL: u32 = u32::MAX;

/// Points bucketed by voxel, with each cell's indices ascending, stored contiguously, and the
/// points themselves copied in the same order so a cell's scan reads memory in sequence.
#[derive(Debug)]
struct CellGrid {
    cell: f32,
    inverse: f32,
    table: VoxelTable,
    starts: Vec<u32>,
    members: Vec<u32>,
    member_points: Vec<[f32; 3]>,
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
        let mut member_points = vec![[0.0f32; 3]; points.len()];
        for (i, &id) in cell_of.iter().enumerate() {
            let at = next[id as usize] as usize;
            members[at] = i as u32;
            member_points[at] = points[i];
            next[id as usize] += 1;
        }
        Ok(Self {
            cell,
            inverse,
            table,
            starts,
            members,
            member_points,
        })
    }

    fn cell_count(&self) -> usize {
        self.starts.len() - 1
    }

    fn cell_id(&self, cell: [i64; 3]) -> Option<u32> {
        pack(cell).and_then(|key| self.table.get(key))
    }

    /// The ids of the 27 cells around `cell` (offsets in x, then y, then z order, each from
    /// -1 to 1), [`NO_CELL`] where empty.
    fn neighbour_ids(&self, cell: [i64; 3]) -> [u32; 27] {
        std::array::from_fn(|offset| {
            let d = [
                offset as i64 / 9 - 1,
                offset as i64 / 3 % 3 - 1,
                offset as i64 % 3 - 1,
            ];
            self.cell_id([cell[0] + d[0], cell[1] + d[1], cell[2] + d[2]])
                .unwrap_or(NO_CELL)
        })
    }

    /// A cell's point indices (ascending) and their positions.
    fn members(&self, id: u32) -> (&[u32], &[[f32; 3]]) {
        let range = self.starts[id as usize] as usize..self.starts[id as usize + 1] as usize;
        (&self.members[range.clone()], &self.member_points[range])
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
                prop_assert_eq!(row[0], expected[0], "the lowest hit comes first");
                let mut found = row[..expected.len()].to_vec();
                found.sort_unstable();
                prop_assert_eq!(&found[..], &expected[..]);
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
        let mut row = n.row(0).to_vec();
        row.sort_unstable();
        assert_eq!(row, [0, 1]);
    }
}
