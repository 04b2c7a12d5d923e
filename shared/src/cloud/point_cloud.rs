use super::CloudError;

/// Where a point came from. The streams see it as a feature, and the browser colours by it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum PointKind {
    /// From the first frame of the episode (the paper's context `c`).
    Context = 0,
    /// From the current frame.
    Current = 1,
    /// Inserted at the end-effector pose for the action stream.
    EndEffector = 2,
}

/// A cloud in structure-of-arrays form: position (m, robot base frame), colour and kind per
/// point. The three arrays always have the same length.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointCloud {
    positions: Vec<[f32; 3]>,
    colors: Vec<[u8; 3]>,
    kinds: Vec<PointKind>,
}

impl PointCloud {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn with_capacity(n: usize) -> Self {
        Self {
            positions: Vec::with_capacity(n),
            colors: Vec::with_capacity(n),
            kinds: Vec::with_capacity(n),
        }
    }

    /// A cloud from its parts; every position must be finite.
    pub fn from_parts(
        positions: Vec<[f32; 3]>,
        colors: Vec<[u8; 3]>,
        kinds: Vec<PointKind>,
    ) -> Result<Self, CloudError> {
        if positions.len() != colors.len() || positions.len() != kinds.len() {
            return Err(CloudError::LengthMismatch {
                positions: positions.len(),
                colors: colors.len(),
                kinds: kinds.len(),
            });
        }
        if let Some(index) = positions.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
            return Err(CloudError::NotFinite { index });
        }
        Ok(Self {
            positions,
            colors,
            kinds,
        })
    }

    /// A cloud of one kind from positions and colours.
    pub fn of_kind(
        positions: Vec<[f32; 3]>,
        colors: Vec<[u8; 3]>,
        kind: PointKind,
    ) -> Result<Self, CloudError> {
        let kinds = vec![kind; positions.len()];
        Self::from_parts(positions, colors, kinds)
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    pub fn positions(&self) -> &[[f32; 3]] {
        &self.positions
    }

    /// Move every point by `offset` (metres, base frame).
    pub fn translate(&mut self, offset: [f32; 3]) {
        for p in &mut self.positions {
            for (v, d) in p.iter_mut().zip(offset) {
                *v += d;
            }
        }
    }

    /// Move every point that is not of kind `except` and lies within `reach` (horizontally,
    /// in x and y) of `centre` by `offset` times `weight` of its squared distance.
    pub fn translate_column(
        &mut self,
        centre: [f32; 2],
        reach: f32,
        weight: impl Fn(f32) -> f32,
        offset: [f32; 3],
        except: PointKind,
    ) {
        let r2 = reach * reach;
        for (p, k) in self.positions.iter_mut().zip(&self.kinds) {
            let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
            let d2 = dx * dx + dy * dy;
            if *k != except && d2 <= r2 {
                let share = weight(d2);
                for (v, d) in p.iter_mut().zip(offset) {
                    *v += d * share;
                }
            }
        }
    }

    /// Replace the colour of every point not of kind `except` by `map` of it.
    pub fn recolour(&mut self, map: impl Fn([u8; 3]) -> [u8; 3], except: PointKind) {
        for (c, k) in self.colors.iter_mut().zip(&self.kinds) {
            if *k != except {
                *c = map(*c);
            }
        }
    }

    pub fn colors(&self) -> &[[u8; 3]] {
        &self.colors
    }

    pub fn kinds(&self) -> &[PointKind] {
        &self.kinds
    }

    /// Append one point. A non-finite position is refused.
    pub fn push(&mut self, position: [f32; 3], color: [u8; 3], kind: PointKind) -> Result<(), CloudError> {
        if !position.iter().all(|v| v.is_finite()) {
            return Err(CloudError::NotFinite { index: self.len() });
        }
        self.positions.push(position);
        self.colors.push(color);
        self.kinds.push(kind);
        Ok(())
    }

    /// The points at `indices`, in that order. Indices come from this crate's own samplers;
    /// one out of range is a bug, so it panics.
    pub fn select(&self, indices: &[u32]) -> Self {
        let mut out = Self::with_capacity(indices.len());
        for &i in indices {
            let i = i as usize;
            out.positions.push(self.positions[i]);
            out.colors.push(self.colors[i]);
            out.kinds.push(self.kinds[i]);
        }
        out
    }

    /// Keep the points for which `keep(position)` is true, in order; returns how many went.
    pub fn retain_positions(&mut self, mut keep: impl FnMut(&[f32; 3]) -> bool) -> usize {
        let before = self.len();
        let mut write = 0;
        for read in 0..before {
            if keep(&self.positions[read]) {
                self.positions[write] = self.positions[read];
                self.colors[write] = self.colors[read];
                self.kinds[write] = self.kinds[read];
                write += 1;
            }
        }
        self.positions.truncate(write);
        self.colors.truncate(write);
        self.kinds.truncate(write);
        before - write
    }

    /// This cloud followed by `other`.
    pub fn extend_from(&mut self, other: &PointCloud) {
        self.positions.extend_from_slice(&other.positions);
        self.colors.extend_from_slice(&other.colors);
        self.kinds.extend_from_slice(&other.kinds);
    }

    /// Number of points of each kind: `[context, current, end effector]`.
    pub fn count_by_kind(&self) -> [usize; 3] {
        let mut counts = [0; 3];
        for k in &self.kinds {
            counts[*k as usize] += 1;
        }
        counts
    }

    /// Axis-aligned bounds `(min, max)`, or `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(mut lo, mut hi), p| {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
            (lo, hi)
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_must_agree_and_be_finite() {
        assert!(matches!(
            PointCloud::from_parts(vec![[0.0; 3]; 2], vec![[0; 3]; 1], vec![PointKind::Current; 2]),
            Err(CloudError::LengthMismatch {
                positions: 2,
                colors: 1,
                kinds: 2
            })
        ));
        assert_eq!(
            PointCloud::of_kind(
                vec![[0.0; 3], [f32::INFINITY, 0.0, 0.0]],
                vec![[0; 3]; 2],
                PointKind::Current
            ),
            Err(CloudError::NotFinite { index: 1 })
        );
        let mut cloud = PointCloud::new();
        assert!(
            cloud
                .push([f32::NAN, 0.0, 0.0], [0; 3], PointKind::Current)
                .is_err()
        );
        assert!(cloud.is_empty());
    }

    #[test]
    fn select_retain_and_counts() {
        let mut cloud = PointCloud::from_parts(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
            vec![[1, 1, 1], [2, 2, 2], [3, 3, 3]],
            vec![PointKind::Context, PointKind::Current, PointKind::Current],
        )
        .unwrap();
        let picked = cloud.select(&[2, 0]);
        assert_eq!(picked.positions(), &[[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert_eq!(picked.colors(), &[[3, 3, 3], [1, 1, 1]]);
        assert_eq!(cloud.count_by_kind(), [1, 2, 0]);
        let removed = cloud.retain_positions(|p| p[0] != 1.0);
        assert_eq!(removed, 1);
        assert_eq!(cloud.colors(), &[[1, 1, 1], [3, 3, 3]]);
        assert_eq!(cloud.kinds(), &[PointKind::Context, PointKind::Current]);
        assert_eq!(cloud.bounds(), Some(([0.0, 0.0, 0.0], [2.0, 0.0, 0.0])));
    }
}
