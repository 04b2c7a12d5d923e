//! Reservoir replay: a fixed-size buffer in which every item ever offered has the same chance
//! of being kept, however early or late it came (CLEAR's buffer, and each SANER module's).

use crate::rng::Rng;

/// A bounded buffer filled by reservoir sampling with random keys, as CLEAR does it: each
/// offered item draws a key in `(0, 1]`; while there is room it is kept, and once the buffer
/// is full it replaces the lowest-keyed item if its own key is higher. The buffer then always
/// holds the items with the highest keys among all offered, a uniform sample of the stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Reservoir<T> {
    capacity: usize,
    entries: Vec<(f32, T)>,
    offered: u64,
}

impl<T: Clone> Reservoir<T> {
    pub fn new(capacity: usize) -> Self {
        Self {
            capacity,
            entries: Vec::with_capacity(capacity.min(1 << 16)),
            offered: 0,
        }
    }

    /// A buffer as saved: its entries with their keys, and how many items it was offered.
    /// Entries beyond `capacity` (a file edited by hand) keep the highest keys.
    pub fn from_parts(capacity: usize, mut entries: Vec<(f32, T)>, offered: u64) -> Self {
        if entries.len() > capacity {
            entries.sort_by(|a, b| b.0.total_cmp(&a.0));
            entries.truncate(capacity);
        }
        Self {
            capacity,
            entries,
            offered,
        }
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// How many items were offered in all, kept or not.
    pub fn offered(&self) -> u64 {
        self.offered
    }

    /// The kept items with their keys, in no meaningful order.
    pub fn entries(&self) -> &[(f32, T)] {
        &self.entries
    }

    pub fn items(&self) -> impl Iterator<Item = &T> {
        self.entries.iter().map(|(_, t)| t)
    }

    /// Offer `item`; true when it was kept.
    pub fn offer(&mut self, item: T, rng: &mut Rng) -> bool {
        self.offered += 1;
        if self.capacity == 0 {
            return false;
        }
        // CLEAR draws from U(0.001, 1); 0 would mark an empty row there, and any positive
        // lower end keeps the keys comparable.
        let key = rng.uniform_f32(0.001, 1.0);
        if self.entries.len() < self.capacity {
            self.entries.push((key, item));
            return true;
        }
        let (lowest, lowest_key) = self
            .entries
            .iter()
            .enumerate()
            .map(|(i, (k, _))| (i, *k))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, f32::INFINITY));
        if key > lowest_key {
            self.entries[lowest] = (key, item);
            true
        } else {
            false
        }
    }

    /// `count` items drawn uniformly with replacement; none from an empty buffer.
    pub fn sample(&self, count: usize, rng: &mut Rng) -> Vec<T> {
        if self.entries.is_empty() {
            return Vec::new();
        }
        (0..count)
            .map(|_| {
                self.entries[rng.below(self.entries.len() as u64) as usize]
                    .1
                    .clone()
            })
            .collect()
    }

    /// Swap up to `count` randomly chosen entries (with their keys) between two buffers: SANER's
    /// sample exchange, which hands each module's critic frames of the other's task.
    pub fn exchange(a: &mut Self, b: &mut Self, count: usize, rng: &mut Rng) -> usize {
        let n = count.min(a.len()).min(b.len());
        for _ in 0..n {
            let i = rng.below(a.len() as u64) as usize;
            let j = rng.below(b.len() as u64) as usize;
            std::mem::swap(&mut a.entries[i], &mut b.entries[j]);
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn early_and_late_items_survive_equally_often() {
        // 20,000 runs of a 100-item buffer over a 1,000-item stream: each item should survive
        // with probability 0.1. Compare the first and last tenth of the stream.
        let (runs, stream, capacity) = (20_000u32, 1_000usize, 100usize);
        let mut rng = Rng::seed_from_u64(11);
        let mut kept = vec![0u32; stream];
        for _ in 0..runs {
            let mut buffer = Reservoir::new(capacity);
            for i in 0..stream {
                buffer.offer(i, &mut rng);
            }
            assert_eq!(buffer.len(), capacity);
            for &i in buffer.items() {
                kept[i] += 1;
            }
        }
        let share = |range: std::ops::Range<usize>| {
            let n = range.len() as f64 * f64::from(runs);
            kept[range].iter().map(|&k| f64::from(k)).sum::<f64>() / n
        };
        let (early, late) = (share(0..100), share(900..1000));
        // Each share is a mean of 2,000,000 Bernoulli(0.1) draws (correlated only within a
        // run), standard error about 0.0003 per share: 0.005 is over ten standard errors,
        // while a buffer that favoured recent items (a FIFO keeps only the last tenth) would
        // miss by 0.1.
        assert!((early - 0.1).abs() < 0.005, "early items kept {early}");
        assert!((late - 0.1).abs() < 0.005, "late items kept {late}");
        assert!((early - late).abs() < 0.005, "{early} vs {late}");
        // And no single item is far off: each is kept in Binomial(20,000, 0.1) runs, sd 42.
        let worst = kept
            .iter()
            .map(|&k| (f64::from(k) - 2000.0).abs())
            .fold(0.0, f64::max);
        assert!(worst < 300.0, "an item's survival count is off by {worst}");
    }

    #[test]
    fn sampling_exchange_and_parts() {
        let mut rng = Rng::seed_from_u64(3);
        let empty: Reservoir<u32> = Reservoir::new(4);
        assert!(empty.sample(3, &mut rng).is_empty());
        let mut a = Reservoir::new(4);
        let mut b = Reservoir::new(4);
        for i in 0..4 {
            a.offer(i, &mut rng);
            b.offer(100 + i, &mut rng);
        }
        assert_eq!(a.sample(10, &mut rng).len(), 10);
        assert!(a.sample(10, &mut rng).iter().all(|&v| v < 4));
        assert_eq!(Reservoir::exchange(&mut a, &mut b, 2, &mut rng), 2);
        assert_eq!((a.len(), b.len()), (4, 4));
        let moved = a.items().filter(|&&v| v >= 100).count();
        assert!(moved <= 2, "{moved} of b's items in a");
        assert_eq!(
            a.items().filter(|&&v| v >= 100).count(),
            b.items().filter(|&&v| v < 100).count()
        );
        let restored = Reservoir::from_parts(4, a.entries().to_vec(), a.offered());
        assert_eq!(restored, a);
        assert_eq!(Reservoir::from_parts(2, a.entries().to_vec(), 4).len(), 2);
        let mut none = Reservoir::new(0);
        assert!(!none.offer(1, &mut rng));
        assert_eq!(none.offered(), 1);
    }
}
