//! Voxel indexing shared by grid pooling and the radius query: a packed key per voxel and an
//! open-addressed table from keys to small integers.
//!
//! A general-purpose hash map costs several times more per lookup here; these tables are
//! rebuilt for every frame and probed millions of times, so the difference is most of a
//! frame's budget.

use crate::rng::Rng;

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
        cell[a] = offset_cell(p[a], inverse)? as i64 - VOXEL_INDEX_LIMIT;
    }
    Some(cell)
}

/// The packed voxel key of a point (as `pack(voxel_of(p))`, in fewer instructions: grid
/// pooling computes one per pixel).
#[inline]
pub(crate) fn key_of(p: &[f32; 3], inverse: f32) -> Option<u64> {
    let x = offset_cell(p[0], inverse)?;
    let y = offset_cell(p[1], inverse)?;
    let z = offset_cell(p[2], inverse)?;
    Some((x << 42) | (y << 21) | z)
}

/// `floor(v * inverse) + VOXEL_INDEX_LIMIT`, if that lies in `[0, 2 * VOXEL_INDEX_LIMIT)`.
///
/// Shifted to be non-negative, the floor is a plain truncation; in f64 the shift is exact
/// (f32 would round values just below a cell border up into the next cell). x86-64's
/// baseline has no rounding instruction, so `f32::floor` would be a library call.
#[inline]
fn offset_cell(v: f32, inverse: f32) -> Option<u64> {
    const LIMIT: f64 = VOXEL_INDEX_LIMIT as f64;
    let shifted = f64::from(v * inverse) + LIMIT;
    (0.0..2.0 * LIMIT).contains(&shifted).then_some(shifted as u64)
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

/// Open addressing with linear probing, kept at most half full; it grows when needed, so a
/// caller may size it for the common case.
#[derive(Debug)]
pub(crate) struct VoxelTable {
    keys: Vec<u64>,
    values: Vec<u32>,
    len: usize,
    shift: u32,
    mask: usize,
}

impl VoxelTable {
    /// A table for about `n` distinct keys before it first grows.
    pub(crate) fn with_capacity(n: usize) -> Self {
        let capacity = (n * 2).next_power_of_two().max(16);
        Self {
            keys: vec![EMPTY; capacity],
            values: vec![0; capacity],
            len: 0,
            shift: 64 - capacity.trailing_zeros(),
            mask: capacity - 1,
        }
    }

    #[inline]
    fn home(&self, key: u64) -> usize {
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> self.shift) as usize
    }

    /// The value stored for `key`, inserting `new_value` first if the key is absent.
    /// Returns `(value, inserted)`.
    #[inline]
    pub(crate) fn get_or_insert(&mut self, key: u64, new_value: u32) -> (u32, bool) {
        let mut h = self.home(key);
        loop {
            if self.keys[h] == EMPTY {
                if (self.len + 1) * 2 > self.keys.len() {
                    self.grow();
                    return self.get_or_insert(key, new_value);
                }
                self.keys[h] = key;
                self.values[h] = new_value;
                self.len += 1;
                return (new_value, true);
            }
            if self.keys[h] == key {
                return (self.values[h], false);
            }
            h = (h + 1) & self.mask;
        }
    }

    #[cold]
    fn grow(&mut self) {
        let mut bigger = Self::with_capacity(self.keys.len());
        for (&k, &v) in self.keys.iter().zip(&self.values) {
            if k != EMPTY {
                bigger.get_or_insert(k, v);
            }
        }
        *self = bigger;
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

/// One uniformly random item per voxel, chosen in a single pass: each voxel keeps a one-item
/// reservoir, in which the `k`-th offer must replace the kept item with probability `1/k`
/// (leaving every offer equally likely). Rather than drawing for every offer, each voxel
/// draws when its next replacement happens: after a replacement at offer `c`, no replacement
/// happens through offer `x` with probability `c / x`, so the next one is at
/// `floor(c / u) + 1` for `u` uniform in `(0, 1]`. A voxel of `n` points then costs about
/// `ln n` draws instead of `n`. Voxels keep the order of their first offer.
#[derive(Debug)]
pub(crate) struct VoxelReservoir {
    table: VoxelTable,
    /// Per voxel: the chosen item, the number of offers so far, and the offer that will
    /// replace the choice next.
    pub(crate) chosen: Vec<u32>,
    seen: Vec<u32>,
    next_replacement: Vec<u32>,
    /// The last voxel offered to and its slot: consecutive pixels of an image mostly share a
    /// voxel, so this skips most table probes.
    last: Option<(u64, usize)>,
}

impl VoxelReservoir {
    pub(crate) fn with_capacity(voxels: usize) -> Self {
        Self {
            table: VoxelTable::with_capacity(voxels),
            chosen: Vec::with_capacity(voxels),
            seen: Vec::with_capacity(voxels),
            next_replacement: Vec::with_capacity(voxels),
            last: None,
        }
    }

    /// Offer `item` to voxel `key`. Returns the voxel's slot if `item` is now its choice (a
    /// new voxel, or a replacement), so the caller can store what goes with it.
    #[inline]
    pub(crate) fn offer(&mut self, key: u64, item: u32, rng: &mut Rng) -> Option<usize> {
        let (slot, inserted) = match self.last {
            Some((last_key, slot)) if last_key == key => (slot, false),
            _ => {
                let (slot, inserted) = self.table.get_or_insert(key, self.chosen.len() as u32);
                self.last = Some((key, slot as usize));
                (slot as usize, inserted)
            }
        };
        if inserted {
            self.chosen.push(item);
            self.seen.push(1);
            self.next_replacement.push(next_replacement(1, rng));
            return Some(slot);
        }
        self.seen[slot] += 1;
        if self.seen[slot] == self.next_replacement[slot] {
            self.chosen[slot] = item;
            self.next_replacement[slot] = next_replacement(self.seen[slot], rng);
            Some(slot)
        } else {
            None
        }
    }
}

/// The offer after `current` that replaces a one-item reservoir's choice.
#[inline]
fn next_replacement(current: u32, rng: &mut Rng) -> u32 {
    // u in (0, 1]; the quotient is at least `current`, so the result is later.
    let u = 1.0 - rng.next_f64();
    let next = (f64::from(current) / u).floor() + 1.0;
    if next >= f64::from(u32::MAX) {
        u32::MAX
    } else {
        next as u32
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
    fn table_grows_past_its_first_capacity() {
        let mut table = VoxelTable::with_capacity(1);
        for i in 0..10_000u32 {
            table.get_or_insert(pack([i64::from(i), 0, 0]).unwrap(), i);
        }
        assert!((0..10_000u32).all(|i| table.get(pack([i64::from(i), 0, 0]).unwrap()) == Some(i)));
    }

    #[test]
    fn cells_are_floors_and_keys_pack_them() {
        for v in [
            -2.5f32,
            -2.0,
            -1e-7,
            -0.0,
            0.0,
            1e-7,
            0.999_999_9,
            1.0,
            3.5,
            -1_000_000.5,
            123_456.7,
        ] {
            let cell = voxel_of(&[v, -v, v * 0.5], 1.0).unwrap();
            assert_eq!(
                cell,
                [v.floor() as i64, (-v).floor() as i64, (v * 0.5).floor() as i64],
                "{v}"
            );
            assert_eq!(key_of(&[v, -v, v * 0.5], 1.0), pack(cell));
        }
        assert_eq!(voxel_of(&[-1.1e6, 0.0, 0.0], 1.0), None);
        assert_eq!(key_of(&[0.0, f32::INFINITY, 0.0], 1.0), None);
        assert_eq!(key_of(&[0.0, 0.0, f32::NAN], 1.0), None);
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
