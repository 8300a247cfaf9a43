//! CSPECK encoder: integer coefficients in, one byte-aligned buffer per bit plane out.
//!
//! Set significance is O(1): `tree[split_point(s)]` holds the bit length of `max |k|` over
//! set `s` (see [`Set::split_point`]: each internal node of a channel's split tree owns a
//! distinct split point, so `N` bytes hold the whole tree); a single coefficient is tested on
//! its magnitude directly.

use super::{bit_len, plane_count, sibling_bits, AdaptiveWriter, BitCoder, BitMask, BitSink, Ctx, Layout, Lists, RawWriter, Run, Set, ALL_SIBLINGS};

/// Encodes `coefs` (all channels concatenated, lengths `channels`) into `nbp` bit planes.
///
/// Returns one buffer per plane, the top plane (`T = 2^(nbp-1)`) first. Each holds that
/// plane's sorting pass then its refinement pass, padded with zero bits to a byte. A plane
/// may be empty (no bits: only when there are no coefficients at all). `nbp` may exceed
/// [`plane_count`] (streams sharing a threshold sequence): the extra top planes then code
/// "all insignificant", one bit per root set.
///
/// # Panics
/// If `channels` does not add up to `coefs.len()`, if `nbp < plane_count(coefs)`, or if there
/// are more than [`super::MAX_COEFFICIENTS`] coefficients (all caller errors).
pub fn encode(coefs: &[i32], channels: &[usize], nbp: u8) -> Vec<Vec<u8>> {
    encode_with(coefs, channels, nbp, RawWriter::new()).0
}

/// [`encode`] with a choice of bit coder ([`BitCoder::Raw`] gives exactly [`encode`]'s output).
/// Decode with [`super::Decoder::with_coder`] and the same `coder`.
///
/// # Panics
/// As [`encode`].
pub fn encode_coded(coefs: &[i32], channels: &[usize], nbp: u8, coder: BitCoder) -> Vec<Vec<u8>> {
    match coder {
        BitCoder::Raw => encode(coefs, channels, nbp),
        BitCoder::Adaptive => encode_with(coefs, channels, nbp, AdaptiveWriter::default()).0,
        BitCoder::Siblings => encode_with(coefs, channels, nbp, AdaptiveWriter { siblings: true, ..Default::default() }).0,
    }
}

/// [`encode`] through any [`BitSink`]; also returns the sink (for its statistics).
pub(crate) fn encode_with<S: BitSink>(
    coefs: &[i32],
    channels: &[usize],
    nbp: u8,
    sink: S,
) -> (Vec<Vec<u8>>, S) {
    let layout = Layout::new(channels);
    assert_eq!(layout.total, coefs.len(), "speck::encode: channel lengths must add up to coefs.len()");
    assert!(nbp >= plane_count(coefs), "speck::encode: nbp {nbp} < plane_count {}", plane_count(coefs));
    let mut enc = Encoder::new(coefs, &layout, sink);
    let mut planes = Vec::with_capacity(usize::from(nbp));
    for p in (0..nbp).rev() {
        enc.sorting_pass(p);
        enc.refinement_pass(p);
        enc.lists.merge_new();
        planes.push(enc.sink.finish_plane());
    }
    (planes, enc.sink)
}

struct Encoder<S> {
    /// `|k|` of every coefficient.
    mag: Vec<u32>,
    /// Sign of every coefficient (set = negative).
    neg: BitMask,
    /// Bit length of the maximum magnitude of each internal set, at its split point.
    tree: Vec<u8>,
    lists: Lists,
    sink: S,
}

impl<S: BitSink> Encoder<S> {
    fn new(coefs: &[i32], layout: &Layout, sink: S) -> Self {
        let mag: Vec<u32> = coefs.iter().map(|k| k.unsigned_abs()).collect();
        let mut neg = BitMask::new(coefs.len());
        for (i, &k) in coefs.iter().enumerate() {
            if k < 0 {
                neg.set(i as u32);
            }
        }
        let mut tree = vec![0u8; coefs.len()];
        for &(start, len) in &layout.channels {
            if len >= 2 {
                build(&mag, &mut tree, Set { start, len });
            }
        }
        Encoder { mag, neg, tree, lists: Lists::new(layout, sink.siblings()), sink }
    }

    /// Bit length of the largest magnitude in `s`: significant at plane `p` iff `> p`.
    #[inline]
    fn set_bits(&self, s: Set) -> u8 {
        if s.len == 1 {
            bit_len(self.mag[s.start as usize])
        } else {
            self.tree[s.split_point() as usize]
        }
    }

    fn sorting_pass(&mut self, p: u8) {
        // LIP, in index order. Nothing joins the LIP during this scan.
        for w in 0..self.lists.lip.words.len() {
            let mut word = self.lists.lip.words[w];
            while word != 0 {
                let i = (w * 64) as u32 + word.trailing_zeros();
                word &= word - 1;
                let sig = bit_len(self.mag[i as usize]) > p;
                self.sink.put(sig, Ctx::LipSig);
                if sig {
                    self.lists.lip.clear(i);
                    self.new_significant(i);
                }
            }
        }
        // LIS, smallest class first. Splitting a set of class c only adds to classes < c,
        // so the list being scanned is never appended to.
        for c in 1..self.lists.lis.len() {
            let mut list = std::mem::take(&mut self.lists.lis[c]);
            let mut keep = 0;
            for j in 0..list.len() {
                let s = list[j];
                let sig = self.set_bits(s) > p;
                let run = self.lists.run_of(s.start);
                let sib = self.lists.siblings(run, s, ALL_SIBLINGS);
                self.sink.put(sig, Ctx::LisSig { class: c as u8, sib });
                if sig {
                    self.code_set(s, p, (run, sibling_bits(sib)));
                } else {
                    list[keep] = s;
                    keep += 1;
                }
            }
            list.truncate(keep);
            self.lists.lis[c] = list;
        }
    }

    /// A significant set: split it and code both halves now. If the first half is
    /// insignificant the second must be significant, so its significance bit is not sent.
    /// `at`: the run of `s` and the sibling bits its halves can have ([`Lists::siblings`]).
    fn code_set(&mut self, s: Set, p: u8, at: (Run, u8)) {
        let (a, b) = s.split();
        let a_sig = self.code_child(a, p, false, false, at);
        self.code_child(b, p, true, !a_sig, at);
    }

    /// Codes a half just split off (`second`: the second half); `known` = significance
    /// inferred. Returns its significance.
    fn code_child(&mut self, s: Set, p: u8, second: bool, known: bool, (run, maybe): (Run, u8)) -> bool {
        let sig = known || self.set_bits(s) > p;
        let mut below = maybe;
        if !known {
            let sib = self.lists.siblings(run, s, maybe);
            self.sink.put(sig, Ctx::ChildSig { class: s.class() as u8, second, sib });
            below = sibling_bits(sib);
        }
        if s.len == 1 {
            if sig {
                self.new_significant(s.start);
            } else {
                self.lists.lip.set(s.start);
            }
        } else if sig {
            self.code_set(s, p, (run, below));
        } else {
            self.lists.lis[s.class()].push(s);
        }
        sig
    }

    #[inline]
    fn new_significant(&mut self, i: u32) {
        self.sink.put(self.neg.get(i), Ctx::Sign);
        self.lists.found(i);
    }

    /// Bit `p` of every coefficient significant since an earlier plane, in index order.
    fn refinement_pass(&mut self, p: u8) {
        for w in 0..self.lists.lsp.words.len() {
            let mut word = self.lists.lsp.words[w];
            while word != 0 {
                let i = w * 64 + word.trailing_zeros() as usize;
                word &= word - 1;
                // p < 32 here: nothing is significant above plane 31.
                let bit = self.mag[i].checked_shr(u32::from(p)).unwrap_or(0) & 1 != 0;
                self.sink.put(bit, Ctx::Refine);
            }
        }
    }
}

/// Fills `tree` for the split tree of `s` (len >= 2); returns the bit length of its maximum.
fn build(mag: &[u32], tree: &mut [u8], s: Set) -> u8 {
    let (a, b) = s.split();
    let ma = if a.len == 1 { bit_len(mag[a.start as usize]) } else { build(mag, tree, a) };
    let mb = if b.len == 1 { bit_len(mag[b.start as usize]) } else { build(mag, tree, b) };
    let m = ma.max(mb);
    tree[s.split_point() as usize] = m;
    m
}
