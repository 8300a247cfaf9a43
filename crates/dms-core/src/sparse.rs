//! Bytes received at arbitrary offsets, kept as disjoint segments: what a range-fed decoder or
//! client holds before it can use them (several requests may overlap or arrive out of order).
//! Deliberately small and allocation-bounded by what is inserted.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::collections::BTreeMap;
use std::ops::Range;

/// Disjoint, non-adjacent byte segments by offset.
#[derive(Default, Debug, Clone)]
pub struct SparseBytes {
    segs: BTreeMap<u64, Seg>,
    held: u64,
}

/// One segment: the bytes `buf[from..]`. Forgetting a segment's head only moves `from` (a
/// decoder consumes a long segment chunk by chunk from its start: copying the rest each time
/// would cost the square of its length); the dead head is dropped once it outweighs the rest.
#[derive(Debug, Clone)]
struct Seg {
    buf: Vec<u8>,
    from: usize,
}

impl Seg {
    fn bytes(&self) -> &[u8] {
        self.buf.get(self.from..).unwrap_or_default()
    }

    fn len(&self) -> u64 {
        self.bytes().len() as u64
    }

    /// Drops the first `k` bytes.
    fn skip(&mut self, k: usize) {
        self.from = (self.from + k).min(self.buf.len());
        if self.from > self.buf.len() / 2 {
            self.buf.drain(..self.from);
            self.from = 0;
        }
    }

    /// Keeps the first `k` bytes.
    fn truncate(&mut self, k: usize) {
        self.buf.truncate(self.from + k);
    }
}

impl SparseBytes {
    /// Stores `bytes` at `start`, merging with touching or overlapping segments (newer bytes win).
    pub fn insert(&mut self, mut start: u64, bytes: &[u8]) {
        if bytes.is_empty() {
            return;
        }
        let mut data = bytes.to_vec();
        // Merge every segment that overlaps or touches [start, end).
        loop {
            let end = start + data.len() as u64;
            let hit = self.segs.range(..=end).next_back().map(|(&s, v)| (s, s + v.len()));
            match hit {
                Some((s, e)) if e >= start => {
                    let Some(old) = self.segs.remove(&s) else { break };
                    self.held -= old.len();
                    let new_start = s.min(start);
                    let new_end = e.max(end);
                    let mut merged = vec![0u8; (new_end - new_start) as usize];
                    let put = |dst: &mut Vec<u8>, at: u64, src: &[u8]| {
                        let o = (at - new_start) as usize;
                        if let Some(d) = dst.get_mut(o..o + src.len()) {
                            d.copy_from_slice(src);
                        }
                    };
                    put(&mut merged, s, old.bytes());
                    put(&mut merged, start, &data); // newer bytes win
                    start = new_start;
                    data = merged;
                }
                _ => break,
            }
        }
        self.held += data.len() as u64;
        self.segs.insert(start, Seg { buf: data, from: 0 });
    }

    /// The bytes of `r` if they have all arrived.
    pub fn get(&self, r: Range<u64>) -> Option<&[u8]> {
        let (&s, v) = self.segs.range(..=r.start).next_back()?;
        let lo = usize::try_from(r.start - s).ok()?;
        let hi = usize::try_from(r.end - s).ok()?;
        v.bytes().get(lo..hi)
    }

    /// The longest received prefix of `r`.
    pub fn prefix(&self, r: Range<u64>) -> &[u8] {
        let Some((&s, v)) = self.segs.range(..=r.start).next_back() else { return &[] };
        let v = v.bytes();
        let lo = (r.start - s) as usize;
        let hi = ((r.end - s) as usize).min(v.len());
        v.get(lo..hi).unwrap_or_default()
    }

    /// Forgets the bytes of `r` (consumed or bad), splitting a segment if needed. Visits only
    /// the segments `r` touches.
    pub fn remove(&mut self, r: Range<u64>) {
        if r.start >= r.end {
            return;
        }
        let before = self.segs.range(..r.start).next_back().filter(|(&s, v)| s + v.len() > r.start).map(|(&s, _)| s);
        let keys: Vec<u64> = before.into_iter().chain(self.segs.range(r.start..r.end).map(|(&k, _)| k)).collect();
        for s in keys {
            let Some(mut v) = self.segs.remove(&s) else { continue };
            let e = s + v.len();
            self.held -= v.len();
            let right = (e > r.end).then(|| {
                if s < r.start {
                    // A hole inside the segment: the right part becomes a segment of its own.
                    let at = v.from + (r.end - s) as usize;
                    Seg { buf: v.buf.get(at..).unwrap_or_default().to_vec(), from: 0 }
                } else {
                    let mut tail = std::mem::replace(&mut v, Seg { buf: Vec::new(), from: 0 });
                    tail.skip((r.end - s) as usize);
                    tail
                }
            });
            if s < r.start {
                v.truncate((r.start - s) as usize);
                self.held += v.len();
                self.segs.insert(s, v);
            }
            if let Some(right) = right {
                self.held += right.len();
                self.segs.insert(r.end, right);
            }
        }
    }

    /// Bytes held.
    pub fn len(&self) -> u64 {
        self.held
    }

    /// Whether no byte is held.
    pub fn is_empty(&self) -> bool {
        self.held == 0
    }

    /// Copies of every held byte inside `ranges`, as (offset, bytes) pieces in offset order.
    pub fn covered(&self, ranges: &[Range<u64>]) -> Vec<(u64, Vec<u8>)> {
        let mut out = Vec::new();
        for r in ranges {
            for (&s, v) in self.segs.range(..r.end) {
                let (a, b) = (s.max(r.start), (s + v.len()).min(r.end));
                if a < b {
                    out.push((a, v.bytes().get((a - s) as usize..(b - s) as usize).unwrap_or_default().to_vec()));
                }
            }
        }
        out
    }

    /// The held segments, as ranges.
    pub fn ranges(&self) -> Vec<Range<u64>> {
        self.segs.iter().map(|(&s, v)| s..s + v.len()).collect()
    }
}

#[cfg(test)]
#[allow(clippy::single_range_in_vec_init)] // ranges of bytes, not lists of integers
mod tests {
    use super::SparseBytes;

    #[test]
    fn merge_get_prefix_remove() {
        let mut s = SparseBytes::default();
        s.insert(10, b"abcd");
        s.insert(20, b"xyz");
        s.insert(13, b"DEFGHIJ"); // overlaps the first, touches the second
        assert_eq!(s.ranges(), vec![10..23]);
        assert_eq!(s.get(10..23), Some(&b"abcDEFGHIJxyz"[..]));
        assert_eq!(s.get(9..12), None);
        assert_eq!(s.prefix(21..30), b"yz");
        s.remove(12..15);
        assert_eq!(s.ranges(), vec![10..12, 15..23]);
        assert_eq!(s.len(), 10);
        assert_eq!(s.covered(&[11..16]), vec![(11, b"b".to_vec()), (15, b"F".to_vec())]);
        s.remove(0..100);
        assert!(s.is_empty());
    }

    /// Random inserts and removes against a byte-per-offset model: the same bytes, the same
    /// segments (maximal runs) and the same count, whatever the order.
    #[test]
    fn matches_a_byte_model() {
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = |m: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % m
        };
        for _ in 0..200 {
            let (mut s, mut model) = (SparseBytes::default(), vec![None::<u8>; 300]);
            for step in 0..40 {
                let a = next(280);
                let b = (a + 1 + next(60)).min(300);
                if next(3) == 0 {
                    s.remove(a..b);
                    model[a as usize..b as usize].fill(None);
                } else {
                    let bytes: Vec<u8> = (a..b).map(|i| (i as u8).wrapping_mul(step + 1)).collect();
                    s.insert(a, &bytes);
                    for (m, &v) in model[a as usize..b as usize].iter_mut().zip(&bytes) {
                        *m = Some(v);
                    }
                }
                let mut runs = Vec::new();
                let mut i = 0;
                while i < model.len() {
                    if model[i].is_some() {
                        let j = (i..model.len()).find(|&j| model[j].is_none()).unwrap_or(model.len());
                        runs.push(i as u64..j as u64);
                        i = j;
                    } else {
                        i += 1;
                    }
                }
                assert_eq!(s.ranges(), runs);
                assert_eq!(s.len(), model.iter().flatten().count() as u64);
                for r in &runs {
                    let want: Vec<u8> = model[r.start as usize..r.end as usize].iter().flatten().copied().collect();
                    assert_eq!(s.get(r.clone()), Some(&want[..]));
                }
            }
        }
    }
}
