use super::{SamplingError, check_finite};
use crate::rng::Rng;

/// Where furthest point sampling starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FpsStart {
    /// At this point index (0 for reproducible policies).
    Fixed(u32),
    /// At a uniformly random index drawn from this seed, as PointNet++ training does.
    Seeded(u64),
}

/// How many centres a sampling ratio keeps: `ceil(ratio * n)`, as torch_cluster's `fps` does,
/// so a non-empty cloud always keeps at least one.
pub fn sample_count(n: usize, ratio: f32) -> Result<usize, SamplingError> {
    if !(ratio.is_finite() && ratio > 0.0 && ratio <= 1.0) {
        return Err(SamplingError::BadRatio(ratio));
    }
    Ok(((n as f64 * f64::from(ratio)).ceil() as usize).min(n))
}

fn start_index(n: usize, start: FpsStart) -> Result<usize, SamplingError> {
    match start {
        FpsStart::Fixed(index) if (index as usize) < n => Ok(index as usize),
        FpsStart::Fixed(index) => Err(SamplingError::BadStart { index, len: n }),
        FpsStart::Seeded(seed) => Ok(Rng::seed_from_u64(seed).below(n as u64) as usize),
    }
}

/// Validate a request; `None` when nothing is to be picked, else the start index.
fn prepare(points: &[[f32; 3]], count: usize, start: FpsStart) -> Result<Option<usize>, SamplingError> {
    check_request(points, count)?;
    if count == 0 {
        return Ok(None);
    }
    start_index(points.len(), start).map(Some)
}

fn check_request(points: &[[f32; 3]], count: usize) -> Result<(), SamplingError> {
    if points.is_empty() {
        return Err(SamplingError::Empty);
    }
    if count > points.len() {
        return Err(SamplingError::TooMany {
            requested: count,
            available: points.len(),
        });
    }
    check_finite(points)
}

#[inline]
fn squared_distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

/// The textbook O(N * S) furthest point sampling: after each pick, every point's distance to
/// the picked set is updated and the furthest point (the lowest index among ties) is next.
/// Picked points are never picked again, so once only duplicates remain the lowest unpicked
/// index is taken. This is the definition [`furthest_point_sampling`] must match exactly.
pub fn furthest_point_sampling_reference(
    points: &[[f32; 3]],
    count: usize,
    start: FpsStart,
) -> Result<Vec<u32>, SamplingError> {
    let mut picked = Vec::with_capacity(count);
    let Some(mut last) = prepare(points, count, start)? else {
        return Ok(picked);
    };
    let mut distance = vec![f32::INFINITY; points.len()];
    picked.push(last as u32);
    distance[last] = f32::NEG_INFINITY;
    while picked.len() < count {
        let q = points[last];
        let mut best = 0;
        let mut best_distance = f32::NEG_INFINITY;
        for (i, (d, p)) in distance.iter_mut().zip(points).enumerate() {
            *d = d.min(squared_distance(*p, q));
            if *d > best_distance {
                best_distance = *d;
                best = i;
            }
        }
        // All remaining points are picked only when count > n, which check_request refused.
        last = best;
        picked.push(last as u32);
        distance[last] = f32::NEG_INFINITY;
    }
    Ok(picked)
}

/// Leaves of the kd-tree hold at most this many points. Larger leaves prune less but scan in
/// tight, vectorised loops; 64 was fastest of 8 to 128 on the benchmark clouds.
const LEAF_SIZE: usize = 64;

/// A node of the kd-tree over the reordered points.
#[derive(Debug, Clone)]
struct Node {
    lo: [f32; 3],
    hi: [f32; 3],
    /// Largest distance-to-picked-set in the subtree, and where it is (position in the
    /// reordered arrays); ties go to the lowest original index.
    max_distance: f32,
    argmax: u32,
    /// Children for an inner node, `None` for a leaf.
    children: Option<(u32, u32)>,
    start: u32,
    end: u32,
}

/// Exact furthest point sampling with a bucketed kd-tree (the QuickFPS idea of Han et al.,
/// 2023): each subtree keeps the largest distance-to-picked-set inside it, and a new pick only
/// visits subtrees whose bounding box could come closer to it than that largest distance.
/// Late in sampling almost every subtree is pruned, so the cost falls far below the reference's
/// O(N * S).
///
/// The picks equal [`furthest_point_sampling_reference`]'s from the same start, index for
/// index: distances are computed with the same floating-point expression, ties go to the
/// lowest original index, and the pruning test is conservative in floating point (a box's
/// lower bound is built from the same rounded differences as its points' distances, and
/// rounding is monotone), so a pruned subtree provably had nothing to update.
pub fn furthest_point_sampling(
    points: &[[f32; 3]],
    count: usize,
    start: FpsStart,
) -> Result<Vec<u32>, SamplingError> {
    let mut picked = Vec::with_capacity(count);
    let Some(first) = prepare(points, count, start)? else {
        return Ok(picked);
    };
    let mut tree = KdTree::build(points);
    let mut last = tree.position_of[first] as usize;
    loop {
        picked.push(tree.original[last]);
        tree.distance[last] = f32::NEG_INFINITY;
        if picked.len() == count {
            return Ok(picked);
        }
        let q = tree.points[last];
        tree.update(0, q, last as u32);
        last = tree.nodes[0].argmax as usize;
    }
}

#[derive(Debug)]
struct KdTree {
    /// Points in tree order, their original indices, and their distance to the picked set.
    points: Vec<[f32; 3]>,
    original: Vec<u32>,
    distance: Vec<f32>,
    /// Tree position of each original index.
    position_of: Vec<u32>,
    nodes: Vec<Node>,
}

impl KdTree {
    fn build(input: &[[f32; 3]]) -> Self {
        let mut order: Vec<u32> = (0..input.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * input.len() / LEAF_SIZE + 2);
        Self::build_node(input, &mut order, 0, &mut nodes);
        let points: Vec<[f32; 3]> = order.iter().map(|&i| input[i as usize]).collect();
        let mut position_of = vec![0u32; input.len()];
        for (pos, &i) in order.iter().enumerate() {
            position_of[i as usize] = pos as u32;
        }
        let mut tree = Self {
            points,
            distance: vec![f32::INFINITY; input.len()],
            original: order,
            position_of,
            nodes,
        };
        tree.refresh_maxima(0);
        tree
    }

    /// Build the subtree over `order` (a slice of the whole order starting at `offset`);
    /// returns its node index.
    fn build_node(input: &[[f32; 3]], order: &mut [u32], offset: usize, nodes: &mut Vec<Node>) -> u32 {
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for &i in order.iter() {
            let p = input[i as usize];
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let id = nodes.len() as u32;
        nodes.push(Node {
            lo,
            hi,
            max_distance: f32::INFINITY,
            argmax: 0,
            children: None,
            start: offset as u32,
            end: (offset + order.len()) as u32,
        });
        let extent = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
        if order.len() <= LEAF_SIZE || extent.iter().all(|&e| e == 0.0) {
            // Within a leaf, tree order is original order, so the first maximum in a scan is
            // also the lowest original index among ties.
            order.sort_unstable();
        } else {
            let axis = (0..3).fold(0, |best, a| if extent[a] > extent[best] { a } else { best });
            let mid = order.len() / 2;
            order.select_nth_unstable_by(mid, |&a, &b| {
                input[a as usize][axis].total_cmp(&input[b as usize][axis])
            });
            let (left, right) = order.split_at_mut(mid);
            let l = Self::build_node(input, left, offset, nodes);
            let r = Self::build_node(input, right, offset + mid, nodes);
            nodes[id as usize].children = Some((l, r));
        }
        id
    }

    /// The better of two candidates `(distance, position)`: larger distance, then lower
    /// original index.
    #[inline]
    fn better(&self, a: (f32, u32), b: (f32, u32)) -> (f32, u32) {
        if b.0 > a.0 || (b.0 == a.0 && self.original[b.1 as usize] < self.original[a.1 as usize]) {
            b
        } else {
            a
        }
    }

    fn refresh_maxima(&mut self, node: u32) {
        let n = node as usize;
        match self.nodes[n].children {
            Some((l, r)) => {
                self.refresh_maxima(l);
                self.refresh_maxima(r);
                self.combine(n, l, r);
            }
            None => self.rescan_leaf(n),
        }
    }

    fn combine(&mut self, n: usize, l: u32, r: u32) {
        let a = (self.nodes[l as usize].max_distance, self.nodes[l as usize].argmax);
        let b = (self.nodes[r as usize].max_distance, self.nodes[r as usize].argmax);
        let (d, at) = self.better(a, b);
        self.nodes[n].max_distance = d;
        self.nodes[n].argmax = at;
    }

    fn rescan_leaf(&mut self, n: usize) {
        let (start, end) = (self.nodes[n].start as usize, self.nodes[n].end as usize);
        let (mut best, mut at) = (f32::NEG_INFINITY, start);
        for (pos, &d) in self.distance[start..end].iter().enumerate() {
            if d > best {
                best = d;
                at = start + pos;
            }
        }
        self.nodes[n].max_distance = best;
        self.nodes[n].argmax = at as u32;
    }

    /// Lower bound of the squared distance from `q` to any point in the node's box, built so
    /// that it never exceeds a contained point's `squared_distance` in floating point.
    #[inline]
    fn lower_bound(node: &Node, q: [f32; 3]) -> f32 {
        let gap = |a: usize| {
            if q[a] < node.lo[a] {
                node.lo[a] - q[a]
            } else if q[a] > node.hi[a] {
                q[a] - node.hi[a]
            } else {
                0.0
            }
        };
        let (gx, gy, gz) = (gap(0), gap(1), gap(2));
        gx * gx + gy * gy + gz * gz
    }

    /// Lower every distance in the subtree to the new pick `q` (at tree position `picked`,
    /// whose own distance was just set to minus infinity) and refresh the maxima.
    fn update(&mut self, node: u32, q: [f32; 3], picked: u32) {
        let n = node as usize;
        let holds_pick = (self.nodes[n].start..self.nodes[n].end).contains(&picked);
        // The subtree holding the pick must be refreshed even when nothing else changes, or
        // its maximum could still name the point just picked.
        if !holds_pick && Self::lower_bound(&self.nodes[n], q) >= self.nodes[n].max_distance {
            return;
        }
        match self.nodes[n].children {
            Some((l, r)) => {
                self.update(l, q, picked);
                self.update(r, q, picked);
                self.combine(n, l, r);
            }
            None => {
                let (start, end) = (self.nodes[n].start as usize, self.nodes[n].end as usize);
                let (mut best, mut at) = (f32::NEG_INFINITY, start);
                let leaf = self.points[start..end].iter().zip(&mut self.distance[start..end]);
                for (pos, (p, d)) in leaf.enumerate() {
                    let new = squared_distance(*p, q);
                    if new < *d {
                        *d = new;
                    }
                    if *d > best {
                        best = *d;
                        at = start + pos;
                    }
                }
                self.nodes[n].max_distance = best;
                self.nodes[n].argmax = at as u32;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn picks_the_far_outlier_second_and_distinct_indices() {
        let mut points: Vec<[f32; 3]> = (0..50).map(|i| [i as f32 * 0.001, 0.0, 0.0]).collect();
        points.push([5.0, 5.0, 5.0]);
        points.extend((0..50).map(|i| [0.0, i as f32 * 0.001, 0.0]));
        for f in [furthest_point_sampling, furthest_point_sampling_reference] {
            let picks = f(&points, 20, FpsStart::Fixed(0)).unwrap();
            assert_eq!(picks[0], 0);
            assert_eq!(picks[1], 50, "the outlier is furthest from the start");
            let mut sorted = picks.clone();
            sorted.sort_unstable();
            sorted.dedup();
            assert_eq!(sorted.len(), picks.len());
        }
    }

    #[test]
    fn duplicates_and_full_sampling_stay_distinct() {
        let points = vec![[1.0, 2.0, 3.0]; 40];
        let picks = furthest_point_sampling(&points, 40, FpsStart::Fixed(7)).unwrap();
        let mut sorted = picks.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..40).collect::<Vec<u32>>());
        assert_eq!(
            picks,
            furthest_point_sampling_reference(&points, 40, FpsStart::Fixed(7)).unwrap()
        );
    }

    #[test]
    fn refuses_bad_requests() {
        let points = [[0.0f32; 3]; 4];
        assert_eq!(
            furthest_point_sampling(&[], 1, FpsStart::Fixed(0)),
            Err(SamplingError::Empty)
        );
        assert_eq!(
            furthest_point_sampling(&points, 5, FpsStart::Fixed(0)),
            Err(SamplingError::TooMany {
                requested: 5,
                available: 4
            })
        );
        assert_eq!(
            furthest_point_sampling(&points, 2, FpsStart::Fixed(4)),
            Err(SamplingError::BadStart { index: 4, len: 4 })
        );
        assert_eq!(
            furthest_point_sampling(&[[0.0, f32::NAN, 0.0]], 1, FpsStart::Fixed(0)),
            Err(SamplingError::NotFinite { index: 0 })
        );
        assert_eq!(sample_count(6000, 0.5), Ok(3000));
        assert_eq!(sample_count(7, 0.25), Ok(2));
        assert_eq!(sample_count(1, 0.01), Ok(1));
        assert_eq!(sample_count(10, 0.0), Err(SamplingError::BadRatio(0.0)));
    }

    fn cloud() -> impl Strategy<Value = Vec<[f32; 3]>> {
        // A coarse lattice makes exact ties and duplicates common, which is where a fast FPS
        // most easily drifts from the reference.
        prop_oneof![
            prop::collection::vec(prop::array::uniform3(-1.0f32..1.0), 1..600),
            prop::collection::vec(
                prop::array::uniform3((-4i32..4).prop_map(|v| v as f32 * 0.25)),
                1..300
            ),
        ]
    }

    proptest! {
        #[test]
        fn kd_tree_fps_equals_the_reference(points in cloud(), ratio in 0.01f32..=1.0, seed in any::<u64>()) {
            let count = sample_count(points.len(), ratio).unwrap();
            let fast = furthest_point_sampling(&points, count, FpsStart::Seeded(seed)).unwrap();
            let reference = furthest_point_sampling_reference(&points, count, FpsStart::Seeded(seed)).unwrap();
            prop_assert_eq!(fast, reference);
        }
    }
}
