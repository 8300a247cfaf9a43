//! CSPECK decoder: applies bit planes one at a time, top plane first, and reconstructs at any
//! point. It mirrors the encoder step for step (`encode.rs`): every branch below must match
//! the encoder's exactly, or the two desynchronise.
//!
//! Safe on untrusted bytes: the work and memory are bounded by the channel layout the caller
//! gives (the lists always partition the coefficients), reading stops at the first bit that
//! is not there, and no indexing can panic.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use super::{sibling_bits, AdaptiveReader, BitCoder, BitSource, Ctx, Layout, Lists, Models, RawReader, Run, Set, ALL_SIBLINGS};

/// How a plane's data ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlaneStatus {
    /// The plane's sorting and refinement passes ended inside the data (any bytes after
    /// the pass, padding included, are ignored). With [`BitCoder::Adaptive`] this can also be
    /// the answer for a chunk missing some of its final flush bytes, when every symbol of the
    /// plane was still decodable from real data: the plane is then exactly decoded.
    Complete,
    /// The data ran out before the passes ended: everything up to the last bit present is
    /// applied, nothing after it. The decoder is now finished: see [`DecodeError::AfterCut`].
    Cut,
}

/// A plane the decoder refuses to apply. Either is a caller error; the decoder's state and
/// reconstruction are left unchanged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A previous plane was [`PlaneStatus::Cut`]: later planes depend on the bits it lacks.
    #[error("speck: plane {plane} refused: an earlier plane was cut short")]
    AfterCut { plane: u8 },
    /// All `nbp` planes were already decoded.
    #[error("speck: all {nbp} planes are already decoded")]
    NoMorePlanes { nbp: u8 },
}

/// Progressive CSPECK decoder for one stream (one channel layout, one `nbp`).
///
/// Feed the plane buffers of [`super::encode`] in order with [`Decoder::decode_plane`]; call
/// [`Decoder::estimates`] whenever an estimate is wanted.
#[derive(Clone, Debug)]
pub struct Decoder {
    lists: Lists,
    /// Current estimate of every coefficient in the integer domain (0 = not significant).
    est: Vec<f64>,
    nbp: u8,
    decoded: u8,
    cut: bool,
    coder: BitCoder,
    /// Adaptive probabilities (used by [`BitCoder::Adaptive`] only).
    models: Models,
}

impl Decoder {
    /// A decoder for raw-bit streams ([`super::encode`]) of channels of lengths `channels`
    /// (concatenated in order) coded with `nbp` bit planes. Allocates O(total length),
    /// independent of any coded bytes.
    ///
    /// # Panics
    /// If the lengths add up to more than [`super::MAX_COEFFICIENTS`].
    #[cfg(any(test, feature = "bench"))] // the codec's streams name their coder (`with_coder`)
    pub fn new(channels: &[usize], nbp: u8) -> Decoder {
        Decoder::with_coder(channels, nbp, BitCoder::Raw)
    }

    /// [`Decoder::new`] for a stream written by [`super::encode_coded`] with `coder`.
    ///
    /// # Panics
    /// As [`Decoder::new`].
    pub fn with_coder(channels: &[usize], nbp: u8, coder: BitCoder) -> Decoder {
        let layout = Layout::new(channels);
        Decoder {
            lists: Lists::new(&layout, coder == BitCoder::Siblings),
            est: vec![0.0; layout.total],
            nbp,
            decoded: 0,
            cut: false,
            coder,
            models: Models::default(),
        }
    }

    /// Applies the next bit plane (`T = 2^(nbp - 1 - planes_decoded())`) from its buffer.
    ///
    /// Any byte string is accepted: a truncated chunk decodes as far as it goes and returns
    /// [`PlaneStatus::Cut`]. Coefficients whose sign bit was not reached stay exactly zero.
    ///
    /// # Errors
    /// [`DecodeError::AfterCut`] once a plane was cut, [`DecodeError::NoMorePlanes`] after
    /// `nbp` complete planes. Nothing is changed then.
    pub fn decode_plane(&mut self, bytes: &[u8]) -> Result<PlaneStatus, DecodeError> {
        match self.coder {
            BitCoder::Raw => self.decode_plane_with(&mut RawReader::new(bytes)),
            BitCoder::Adaptive | BitCoder::Siblings => {
                // The models live in the decoder across planes; lend them to the reader.
                let mut models = std::mem::take(&mut self.models);
                let status = self.decode_plane_with(&mut AdaptiveReader::new(bytes, &mut models));
                self.models = models;
                status
            }
        }
    }

    /// [`Decoder::decode_plane`] from any [`BitSource`].
    pub(crate) fn decode_plane_with<R: BitSource>(&mut self, r: &mut R) -> Result<PlaneStatus, DecodeError> {
        if self.cut {
            return Err(DecodeError::AfterCut { plane: self.decoded });
        }
        if self.decoded >= self.nbp {
            return Err(DecodeError::NoMorePlanes { nbp: self.nbp });
        }
        let p = self.nbp - 1 - self.decoded;
        match self.plane(p, r) {
            Some(()) => {
                self.decoded += 1;
                Ok(PlaneStatus::Complete)
            }
            None => {
                self.cut = true;
                Ok(PlaneStatus::Cut)
            }
        }
    }

    /// Number of planes decoded completely (a cut plane is not counted).
    pub fn planes_decoded(&self) -> u8 {
        self.decoded
    }

    /// The `nbp` this decoder was made for.
    pub fn nbp(&self) -> u8 {
        self.nbp
    }

    /// True once a plane was cut: no further plane can be applied.
    pub fn is_cut(&self) -> bool {
        self.cut
    }

    /// The current estimate of every coefficient (integer domain, multiply by the step to
    /// dequantize), in layout order.
    ///
    /// A coefficient found significant at `T` is known to lie in `[T, 2T - 1]`; its estimate is
    /// the midpoint `1.5T - 0.5` (the middle of the union of the midtread cells), and each
    /// refinement bit at `T'` halves the interval, moving the estimate by `±T'/2`. After plane
    /// `T = 1` the values are the exact integers. Coefficients not yet significant, or whose
    /// sign bit was not received, are 0.
    pub fn estimates(&self) -> &[f64] {
        &self.est
    }

    /// One plane: sorting pass, refinement pass. `None` = the data ended.
    fn plane<R: BitSource>(&mut self, p: u8, r: &mut R) -> Option<()> {
        let t = 2f64.powi(i32::from(p));
        let start = 1.5 * t - 0.5;
        self.sorting_pass(p, start, r)?;
        self.refinement_pass(t * 0.5, r)?;
        self.lists.merge_new();
        Some(())
    }

    fn sorting_pass<R: BitSource>(&mut self, p: u8, start: f64, r: &mut R) -> Option<()> {
        // LIP, in index order (mirrors `Encoder::sorting_pass`).
        for w in 0..self.lists.lip.words.len() {
            let mut word = self.lists.lip.words.get(w).copied().unwrap_or(0);
            while word != 0 {
                let i = (w * 64) as u32 + word.trailing_zeros();
                word &= word - 1;
                if r.get(Ctx::LipSig)? {
                    self.lists.lip.clear(i);
                    self.new_significant(i, start, r)?;
                }
            }
        }
        // LIS, smallest class first; halves of a split set only go to smaller classes.
        for c in 1..self.lists.lis.len() {
            let mut list = std::mem::take(self.lists.lis.get_mut(c)?);
            let mut keep = 0;
            for j in 0..list.len() {
                let Some(&s) = list.get(j) else { break };
                let run = self.lists.run_of(s.start);
                let sib = self.lists.siblings(run, s, ALL_SIBLINGS);
                if r.get(Ctx::LisSig { class: c as u8, sib })? {
                    self.code_set(s, (p, run, sibling_bits(sib)), start, r)?;
                } else {
                    if let Some(slot) = list.get_mut(keep) {
                        *slot = s;
                    }
                    keep += 1;
                }
            }
            list.truncate(keep);
            if let Some(l) = self.lists.lis.get_mut(c) {
                *l = list;
            }
        }
        Some(())
    }

    /// `at`: the plane, the run of `s` and the sibling bits its halves can have
    /// ([`Lists::siblings`]).
    fn code_set<R: BitSource>(&mut self, s: Set, at: (u8, Run, u8), start: f64, r: &mut R) -> Option<()> {
        let (a, b) = s.split();
        let a_sig = self.code_child(a, at, false, false, start, r)?;
        self.code_child(b, at, true, !a_sig, start, r)?;
        Some(())
    }

    fn code_child<R: BitSource>(
        &mut self,
        s: Set,
        (p, run, maybe): (u8, Run, u8),
        second: bool,
        known: bool,
        start: f64,
        r: &mut R,
    ) -> Option<bool> {
        let mut below = maybe;
        let sig = known || {
            let sib = self.lists.siblings(run, s, maybe);
            below = sibling_bits(sib);
            r.get(Ctx::ChildSig { class: s.class() as u8, second, sib })?
        };
        if s.len == 1 {
            if sig {
                self.new_significant(s.start, start, r)?;
            } else {
                self.lists.lip.set(s.start);
            }
        } else if sig {
            self.code_set(s, (p, run, below), start, r)?;
        } else if let Some(l) = self.lists.lis.get_mut(s.class()) {
            l.push(s);
        }
        Some(sig)
    }

    /// Reads the sign of a newly significant coefficient; without it the value stays 0.
    #[inline]
    fn new_significant<R: BitSource>(&mut self, i: u32, start: f64, r: &mut R) -> Option<()> {
        let neg = r.get(Ctx::Sign)?;
        if let Some(e) = self.est.get_mut(i as usize) {
            // The sign bit is 1 for a negative coefficient. Branch-free: signs are 50/50, and a
            // branch on them was the decoder's most mispredicted (perf: a quarter of the
            // set-partitioning samples sat just after it).
            *e = f64::from_bits(start.to_bits() | (u64::from(neg) << 63));
        }
        self.lists.found(i);
        Some(())
    }

    fn refinement_pass<R: BitSource>(&mut self, half: f64, r: &mut R) -> Option<()> {
        for (w, &word) in self.lists.lsp.words.iter().enumerate() {
            let mut word = word;
            while word != 0 {
                let i = w * 64 + word.trailing_zeros() as usize;
                word &= word - 1;
                let up = r.get(Ctx::Refine)?;
                if let Some(e) = self.est.get_mut(i) {
                    // Toward larger magnitude if the bit is 1: +-half with the sign of `e`,
                    // negated for a 0 bit. Branch-free (the bits are ~50/50).
                    let toward = half.copysign(*e).to_bits() ^ (u64::from(!up) << 63);
                    *e += f64::from_bits(toward);
                }
            }
        }
        Some(())
    }
}
