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

/// A set of byte offsets, kept as disjoint, non-adjacent half-open ranges (touching or
/// overlapping ranges merge): which bytes of a file a range-fed client has, or still wants,
/// without the bytes themselves ([`SparseBytes`] holds those).
///
/// Every operation visits only the ranges it touches.
///
/// ```
/// use dms_core::sparse::RangeSet;
///
/// let mut have: RangeSet = [20..30, 0..10, 10..12].into_iter().collect();
/// assert_eq!(have.to_vec(), vec![0..12, 20..30]);
/// have.remove(5..25);
/// assert_eq!(have.to_vec(), vec![0..5, 25..30]);
/// assert_eq!(have.len(), 10);
/// assert!(have.contains(1..4) && !have.contains(4..6));
/// // What of two wanted ranges is still missing, range by range, in their order.
/// assert_eq!(have.missing(&[0..10, 28..40]), vec![5..10, 30..40]);
/// ```
#[derive(Default, Debug, Clone, PartialEq, Eq)]
pub struct RangeSet {
    /// start -> end of each range.
    map: BTreeMap<u64, u64>,
    /// The sum of the ranges' lengths.
    len: u64,
}

impl RangeSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the offsets of `r` (an empty range adds nothing).
    pub fn insert(&mut self, r: Range<u64>) {
        if r.start >= r.end {
            return;
        }
        let (mut lo, mut hi) = (r.start, r.end);
        // Ends grow with starts: the ranges touching [lo, hi) are the last ones starting at or
        // before hi, back to the first that ends before lo.
        let hits: Vec<(u64, u64)> = self.map.range(..=hi).rev().take_while(|(_, &e)| e >= lo).map(|(&s, &e)| (s, e)).collect();
        for (s, e) in hits {
            self.map.remove(&s);
            self.len -= e - s;
            lo = lo.min(s);
            hi = hi.max(e);
        }
        self.map.insert(lo, hi);
        self.len += hi - lo;
    }

    /// Takes out the offsets of `r`, splitting a range if needed.
    pub fn remove(&mut self, r: Range<u64>) {
        if r.start >= r.end {
            return;
        }
        let hits: Vec<(u64, u64)> = self.map.range(..r.end).rev().take_while(|(_, &e)| e > r.start).map(|(&s, &e)| (s, e)).collect();
        for (s, e) in hits {
            self.map.remove(&s);
            self.len -= e - s;
            if s < r.start {
                self.map.insert(s, r.start);
                self.len += r.start - s;
            }
            if e > r.end {
                self.map.insert(r.end, e);
                self.len += e - r.end;
            }
        }
    }

    /// Whether every offset of `r` is in the set (an empty range is).
    pub fn contains(&self, r: Range<u64>) -> bool {
        r.start >= r.end || self.map.range(..=r.start).next_back().is_some_and(|(_, &e)| e >= r.end)
    }

    /// The parts of `ranges` not in the set: for each range in turn, its gaps in offset order.
    pub fn missing(&self, ranges: &[Range<u64>]) -> Vec<Range<u64>> {
        let mut out = Vec::new();
        for r in ranges {
            let mut at = r.start;
            let before = self.map.range(..r.start).next_back().filter(|(_, &e)| e > r.start);
            for (&s, &e) in before.into_iter().chain(self.map.range(r.start..r.end)) {
                if s > at {
                    out.push(at..s);
                }
                at = at.max(e);
            }
            if at < r.end {
                out.push(at..r.end);
            }
        }
        out
    }

    /// How many offsets the set holds.
    pub fn len(&self) -> u64 {
        self.len
    }

    /// Whether the set holds no offset.
    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// The ranges, in offset order.
    pub fn iter(&self) -> impl Iterator<Item = Range<u64>> + '_ {
        self.map.iter().map(|(&s, &e)| s..e)
    }

    /// The ranges, in offset order, as a vector.
    pub fn to_vec(&self) -> Vec<Range<u64>> {
        self.iter().collect()
    }
}

impl Extend<Range<u64>> for RangeSet {
    fn extend<I: IntoIterator<Item = Range<u64>>>(&mut self, iter: I) {
        for r in iter {
            self.insert(r);
        }
    }
}

impl FromIterator<Range<u64>> for RangeSet {
    /// The union of the ranges: sorted, overlapping and touching ones merged, empty ones dropped.
    fn from_iter<I: IntoIterator<Item = Range<u64>>>(iter: I) -> Self {
        let mut set = RangeSet::new();
        set.extend(iter);
        set
    }
}

#[cfg(test)]
#[allow(clippy::single_range_in_vec_init)] // ranges of bytes, not lists of integers
#[allow(clippy::indexing_slicing)] // the models index freely
mod tests {
    use super::{RangeSet, SparseBytes};
    use dms_e2e::Rng;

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
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        let mut next = |m: u64| rng.below(m);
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

    #[test]
    fn range_set_insert_remove_missing() {
        let mut s = RangeSet::new();
        s.insert(0..10);
        s.insert(20..30);
        s.insert(10..12); // touches: merges
        s.insert(3..3); // empty: nothing
        assert_eq!(s.to_vec(), vec![0..12, 20..30]);
        assert_eq!(s.missing(&[0..10, 20..30]), vec![]);
        assert_eq!(s.missing(&[5..40]), vec![12..20, 30..40]);
        s.remove(5..25);
        assert_eq!(s.to_vec(), vec![0..5, 25..30]);
        assert_eq!(s.len(), 10);
        s.remove(7..7);
        assert_eq!(s.to_vec(), vec![0..5, 25..30]);
        assert!(s.contains(0..5) && s.contains(9..9) && !s.contains(4..6) && !s.contains(24..26));
        let sorted: RangeSet = [5..6, 0..2, 2..4, 3..3].into_iter().collect();
        assert_eq!(sorted.to_vec(), vec![0..4, 5..6]);
        // Range by range, gaps in order; the wanted ranges need not be sorted.
        let have: RangeSet = [2..4, 8..22].into_iter().collect();
        assert_eq!(have.missing(&[20..30, 0..10]), vec![22..30, 0..2, 4..8]);
        s.remove(0..100);
        assert!(s.is_empty());
        assert_eq!(s.len(), 0);
    }

    /// Random inserts and removes against an offset-by-offset model: the same maximal runs,
    /// count, membership and gaps.
    #[test]
    fn range_set_matches_a_model() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for _ in 0..200 {
            let (mut s, mut model) = (RangeSet::new(), [false; 300]);
            for _ in 0..40 {
                let a = rng.below(290);
                let b = (a + rng.below(40)).min(300);
                let insert = rng.below(3) != 0;
                if insert {
                    s.insert(a..b);
                } else {
                    s.remove(a..b);
                }
                model[a as usize..b as usize].fill(insert);
                let runs = runs(&model, true);
                assert_eq!(s.to_vec(), runs);
                assert_eq!(s.len(), model.iter().filter(|&&m| m).count() as u64);
                let (c, d) = (rng.below(300), rng.below(300));
                let want = c.min(d)..c.max(d);
                assert_eq!(s.contains(want.clone()), model[want.start as usize..want.end as usize].iter().all(|&m| m));
                let gaps: Vec<_> = runs_in(&model, false, want.clone());
                assert_eq!(s.missing(&[want]), gaps);
            }
        }
    }

    /// The maximal runs of `value` in `model`.
    fn runs(model: &[bool], value: bool) -> Vec<std::ops::Range<u64>> {
        runs_in(model, value, 0..model.len() as u64)
    }

    fn runs_in(model: &[bool], value: bool, within: std::ops::Range<u64>) -> Vec<std::ops::Range<u64>> {
        let mut out = Vec::new();
        let mut i = within.start as usize;
        while i < within.end as usize {
            if model[i] == value {
                let j = (i..within.end as usize).find(|&j| model[j] != value).unwrap_or(within.end as usize);
                out.push(i as u64..j as u64);
                i = j;
            } else {
                i += 1;
            }
        }
        out
    }
}
