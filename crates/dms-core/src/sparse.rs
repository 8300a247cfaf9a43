//! Bytes received at arbitrary offsets, kept as disjoint segments: what a range-fed decoder or
//! client holds before it can use them (several requests may overlap or arrive out of order).
//! Deliberately small and allocation-bounded by what is inserted.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::collections::BTreeMap;
use std::ops::Range;

/// Disjoint, non-adjacent byte segments by offset.
#[derive(Default, Debug, Clone)]
pub struct SparseBytes {
    segs: BTreeMap<u64, Vec<u8>>,
    held: u64,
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
            let hit = self.segs.range(..=end).next_back().map(|(&s, v)| (s, s + v.len() as u64));
            match hit {
                Some((s, e)) if e >= start => {
                    let Some(old) = self.segs.remove(&s) else { break };
                    self.held -= old.len() as u64;
                    let new_start = s.min(start);
                    let new_end = e.max(end);
                    let mut merged = vec![0u8; (new_end - new_start) as usize];
                    let put = |dst: &mut Vec<u8>, at: u64, src: &[u8]| {
                        let o = (at - new_start) as usize;
                        if let Some(d) = dst.get_mut(o..o + src.len()) {
                            d.copy_from_slice(src);
                        }
                    };
                    put(&mut merged, s, &old);
                    put(&mut merged, start, &data); // newer bytes win
                    start = new_start;
                    data = merged;
                }
                _ => break,
            }
        }
        self.held += data.len() as u64;
        self.segs.insert(start, data);
    }

    /// The bytes of `r` if they have all arrived.
    pub fn get(&self, r: Range<u64>) -> Option<&[u8]> {
        let (&s, v) = self.segs.range(..=r.start).next_back()?;
        let lo = usize::try_from(r.start - s).ok()?;
        let hi = usize::try_from(r.end - s).ok()?;
        v.get(lo..hi)
    }

    /// The longest received prefix of `r`.
    pub fn prefix(&self, r: Range<u64>) -> &[u8] {
        let Some((&s, v)) = self.segs.range(..=r.start).next_back() else { return &[] };
        let lo = (r.start - s) as usize;
        let hi = ((r.end - s) as usize).min(v.len());
        v.get(lo..hi).unwrap_or_default()
    }

    /// Forgets the bytes of `r` (consumed or bad), splitting a segment if needed.
    pub fn remove(&mut self, r: Range<u64>) {
        let keys: Vec<u64> = self.segs.range(..r.end).map(|(&k, _)| k).collect();
        for s in keys {
            let Some(v) = self.segs.remove(&s) else { continue };
            let e = s + v.len() as u64;
            if e <= r.start {
                self.segs.insert(s, v);
                continue;
            }
            self.held -= v.len() as u64;
            if s < r.start {
                let left = v.get(..(r.start - s) as usize).unwrap_or_default().to_vec();
                self.held += left.len() as u64;
                self.segs.insert(s, left);
            }
            if e > r.end {
                let right = v.get((r.end - s) as usize..).unwrap_or_default().to_vec();
                self.held += right.len() as u64;
                self.segs.insert(r.end, right);
            }
        }
    }

    /// Bytes held.
    pub fn len(&self) -> u64 {
        self.held
    }

    pub fn is_empty(&self) -> bool {
        self.held == 0
    }

    /// Copies of every held byte inside `ranges`, as (offset, bytes) pieces in offset order.
    pub fn covered(&self, ranges: &[Range<u64>]) -> Vec<(u64, Vec<u8>)> {
        let mut out = Vec::new();
        for r in ranges {
            for (&s, v) in self.segs.range(..r.end) {
                let (a, b) = (s.max(r.start), (s + v.len() as u64).min(r.end));
                if a < b {
                    out.push((a, v.get((a - s) as usize..(b - s) as usize).unwrap_or_default().to_vec()));
                }
            }
        }
        out
    }

    /// The held segments, as ranges.
    pub fn ranges(&self) -> Vec<Range<u64>> {
        self.segs.iter().map(|(&s, v)| s..s + v.len() as u64).collect()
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
}
