//! Voxel indexing shared by grid pooling and the radius query: a packed key per voxel and an
//! open-addressed table from keys to small integers.
//!
//! A general-purpose hash map costs several times more per lookup here; these tables are
//! rebuilt for every frame and probed millions of times, so the difference is most of a
//! frame's budget.

/// Voxel indices are packed 21 bits per axis, so a point may lie at most this many voxels from
/// the origin on any axis (10 km at 1 cm).
pub(crate) const VOXEL_INDEX_LIMIT: i64 = 1 << 20;
const EMPTY: u64 = u64::MAX;

/// The voxel of a point, `floor(p * inverse)` per axis, or `None` if a coordinate is not
/// finite or off the grid.
#[inline]
pub(crate) fn voxel_of(p: &[f32; 3], inverse: f32) -> Option<[i64; 3]> {
    let mut cell = [0i64; 3];
    for a in 0..3 {
        let c = (p[a] * inverse).floor();
        if !c.is_finite() || c.abs() >= VOXEL_INDEX_LIMIT as f32 {
            return None;
        }
        cell[a] = c as i64;
    }
    Some(cell)
}

/// A voxel's packed key; `None` off the grid. Never equal to the table's empty marker, since
/// 63 bits are used.
#[inline]
pub(crate) fn pack(cell: [i64; 3]) -> Option<u64> {
    let mut key = 0u64;
    for c in cell {
        if c.abs() >= VOXEL_INDEX_LIMIT {
            return None;
        }
        key = (key << 21) | ((c + VOXEL_INDEX_LIMIT) as u64);
    }
    Some(key)
}

/// Open addressing with linear probing, sized for at most half full.
#[derive(Debug)]
pub(crate) struct VoxelTable {
    keys: Vec<u64>,
    values: Vec<u32>,
    shift: u32,
    mask: usize,
}

impl VoxelTable {
    /// A table for up to `n` distinct keys.
    pub(crate) fn with_capacity(n: usize) -> Self {
        let capacity = (n * 2).next_power_of_two().max(16);
        Self {
            keys: vec![EMPTY; capacity],
            values: vec![0; capacity],
            shift: 64 - capacity.trailing_zeros(),
            mask: capacity - 1,
        }
    }

    #[inline]
    fn home(&self, key: u64) -> usize {
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> self.shift) as usize
    }

    /// The value stored for `key`, inserting `new_value` first if the key is absent.
    /// Returns `(value, inserted)`. Inserting more keys than the capacity asked for is a bug.
    #[inline]
    pub(crate) fn get_or_insert(&mut self, key: u64, new_value: u32) -> (u32, bool) {
        let mut h = self.home(key);
        loop {
            if self.keys[h] == EMPTY {
                self.keys[h] = key;
                self.values[h] = new_value;
                return (new_value, true);
            }
            if self.keys[h] == key {
                return (self.values[h], false);
            }
            h = (h + 1) & self.mask;
        }
    }

    #[inline]
    pub(crate) fn get(&self, key: u64) -> Option<u32> {
        let mut h = self.home(key);
        loop {
            match self.keys[h] {
                EMPTY => return None,
                k if k == key => return Some(self.values[h]),
                _ => h = (h + 1) & self.mask,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_round_trip() {
        let mut table = VoxelTable::with_capacity(1000);
        for i in 0..1000u64 {
            let key = pack([i as i64 - 500, (i * 7) as i64 % 13, -3]).unwrap();
            assert_eq!(table.get_or_insert(key, i as u32), (i as u32, true));
        }
        for i in 0..1000u64 {
            let key = pack([i as i64 - 500, (i * 7) as i64 % 13, -3]).unwrap();
            assert_eq!(table.get(key), Some(i as u32));
            assert_eq!(table.get_or_insert(key, 0), (i as u32, false));
        }
        assert_eq!(table.get(pack([9999, 0, 0]).unwrap()), None);
    }

    #[test]
    fn keys_are_distinct_and_bounded() {
        let a = pack([-1, 0, 0]).unwrap();
        let b = pack([0, -1, 0]).unwrap();
        let c = pack([0, 0, -1]).unwrap();
        assert!(a != b && b != c && a != c);
        assert!(pack([VOXEL_INDEX_LIMIT, 0, 0]).is_none());
        assert_eq!(voxel_of(&[0.015, -0.001, 0.0], 100.0), Some([1, -1, 0]));
        assert_eq!(voxel_of(&[f32::NAN, 0.0, 0.0], 100.0), None);
    }
}
