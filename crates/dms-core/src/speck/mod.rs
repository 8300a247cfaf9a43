//! CSPECK: embedded bit-plane coding of the quantized transform coefficients of several 1-D
//! channels with one shared threshold (paper, section "Spectral Wavelet Transform and CSPECK
//! Encoding": the SPECK passes of the x, y, z vectors are interleaved in each pass).
//!
//! Based on: W. A. Pearlman, A. Islam, N. Nagaraj, A. Said, "Efficient, low-complexity image
//! coding with a set-partitioning embedded block coder" (IEEE TCSVT, 2004), and its colour
//! variant CSPECK (the paper's reference \[2\]). The split into a shared core, an encoder and a
//! decoder follows NCAR's SPERR (`SPECK_INT`, `SPECK1D_INT_ENC`, `SPECK1D_INT_DEC`).
//!
//! What both sides must compute identically lives here:
//! - the channel layout ([`Layout`]): one root set per channel, so a set never crosses a
//!   channel boundary, and nothing about the layout is coded (the caller knows the lengths);
//! - the set representation ([`Set`]: an interval of one channel) and the split rule
//!   ([`Set::split`]: first half `ceil(len/2)`, second half `floor(len/2)`);
//! - the lists ([`Lists`]): LIP (insignificant single coefficients, a bit mask scanned in index
//!   order), LIS (insignificant sets, one list per size class, smallest class first), LSP
//!   (significant coefficients: a mask of those found in earlier planes plus the new ones);
//! - the bit I/O ([`BitSink`], [`BitSource`]) with a context tag per bit ([`Ctx`]), so that an
//!   adaptive binary coder can replace the raw bits ([`RawWriter`], [`RawReader`];
//!   [`AdaptiveWriter`], [`AdaptiveReader`]).
//!
//! Per bit plane `p` (threshold `T = 2^p`, from `p = nbp - 1` down to 0) the encoder emits,
//! into one byte-aligned buffer per plane:
//! 1. the sorting pass: each LIP coefficient in index order (significance bit `|k| >= T`,
//!    then its sign if significant), then each LIS set by size class from the smallest up
//!    (significance bit; a significant set is split and both halves are coded at once, with
//!    SPECK's inference: if the first half is insignificant, the second half is significant
//!    and costs no bit);
//! 2. the refinement pass: bit `p` of every coefficient found significant in an earlier plane,
//!    in index order;
//! 3. zero bits up to the next byte.
//!
//! A sign bit is 1 for a negative coefficient. Every branch depends only on bits already
//! coded, so every prefix of a plane decodes ([`Decoder`]): the decoder stops at the first
//! bit that is missing ([`PlaneStatus::Cut`]), so a coefficient whose sign did not arrive stays
//! 0 (SPERR's decoder pads with zeros instead and can show a spurious `+1.5T`); after a cut
//! it refuses further planes ([`DecodeError::AfterCut`]).
//!
//! Reconstruction (decoder): a coefficient significant at `T` starts at `1.5T - 0.5`, the
//! midpoint of the integers `[T, 2T - 1]`; each refinement bit at `T'` moves it `±T'/2`; after
//! `T = 1` it is exact. Deviation: SPERR uses `1.5T - 1`; `-0.5` is what makes the last plane
//! land on the integers with a `±T'/2` rule.
//!
//! Deviation: LIP and LSP are bit masks over the coefficients (as in SPERR), not `Vec`s: they
//! are scanned in index order at N/64 words per plane, with O(1) insertion and removal. LIS
//! and the new-significant list are `Vec`s reused from plane to plane.
//!
//! Bits go raw by default; [`BitCoder::Adaptive`] sends the same symbols through the adaptive
//! range coder of `entropy.rs` (opt-in; see its measurements), and [`BitCoder::Siblings`] also
//! conditions the sets' significance bits on the sibling channels (see [`Lists::siblings`]).

mod decode;
mod encode;

// Used by the container and the progressive decoder (outside this module).
#[allow(unused_imports)]
pub use decode::{DecodeError, Decoder, PlaneStatus};
#[allow(unused_imports)]
pub use encode::{encode, encode_coded};

use crate::entropy::{Bit, Decoder as RangeDecoder, Encoder as RangeEncoder};

/// Largest total number of coefficients in one stream (set bounds are `u32`).
pub const MAX_COEFFICIENTS: usize = u32::MAX as usize;

/// Number of size classes: a set of length `len >= 2` has class `ceil(log2(len))` in `1..=32`.
const CLASSES: usize = 33;

/// The number of bit planes needed for `coefs`: the bit length of the largest `|k|` (0 if all
/// are zero). At most 32 (for `i32::MIN`).
pub fn plane_count(coefs: &[i32]) -> u8 {
    let max = coefs.iter().map(|k| k.unsigned_abs()).max().unwrap_or(0);
    bit_len(max)
}

/// Bit length of `v` (0 for 0).
#[inline]
pub(crate) fn bit_len(v: u32) -> u8 {
    // At most 32: always fits.
    (u32::BITS - v.leading_zeros()) as u8
}

/// A set: the interval `start .. start + len` of the concatenated coefficients, always inside
/// one channel. Sets of length 1 are coefficients (they live in the LIP / LSP instead).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Set {
    pub start: u32,
    pub len: u32,
}

impl Set {
    /// Length of the first half: `ceil(len / 2)`.
    #[inline]
    pub fn first_len(self) -> u32 {
        self.len - self.len / 2
    }

    /// Index of the first coefficient of the second half. For `len >= 2` this is strictly
    /// inside the set, and distinct sets of one channel have distinct split points (every
    /// internal node of the split tree owns the boundary between its two halves), which is
    /// what lets the encoder store the split tree's maxima in one array of `N` entries.
    #[inline]
    pub fn split_point(self) -> u32 {
        self.start + self.first_len()
    }

    /// The two halves (first `ceil(len/2)`, second `floor(len/2)`). Only for `len >= 2`.
    #[inline]
    pub fn split(self) -> (Set, Set) {
        let a = self.first_len();
        (Set { start: self.start, len: a }, Set { start: self.start + a, len: self.len - a })
    }

    /// Size class `ceil(log2(len))` (1 for length 2, 2 for 3..=4, 3 for 5..=8, ...).
    /// Halving a set of class `c` gives sets of class at most `c - 1`.
    #[inline]
    pub fn class(self) -> usize {
        usize::from(bit_len(self.len.saturating_sub(1)))
    }
}

/// The channel layout: where each channel starts. Derived from the lengths alone.
#[derive(Clone, Debug)]
pub struct Layout {
    /// `(start, len)` of each channel, in order.
    pub channels: Vec<(u32, u32)>,
    /// Total number of coefficients.
    pub total: usize,
}

impl Layout {
    /// The layout of channels of the given lengths, concatenated in order.
    ///
    /// # Panics
    /// If the lengths add up to more than [`MAX_COEFFICIENTS`] (a caller error: the layout
    /// comes from the caller, never from coded bytes).
    pub fn new(lengths: &[usize]) -> Layout {
        let mut channels = Vec::with_capacity(lengths.len());
        let mut total: usize = 0;
        for &len in lengths {
            let start = total;
            total = total
                .checked_add(len)
                .filter(|&t| t <= MAX_COEFFICIENTS)
                .unwrap_or_else(|| panic!("speck: more than {MAX_COEFFICIENTS} coefficients"));
            // Both fit: start + len = total <= u32::MAX.
            channels.push((start as u32, len as u32));
        }
        Layout { channels, total }
    }
}

/// A fixed-size bit set, 64 indices per word, bit `i % 64` of word `i / 64`.
#[derive(Clone, Debug, Default)]
pub struct BitMask {
    pub words: Vec<u64>,
}

impl BitMask {
    pub fn new(len: usize) -> BitMask {
        BitMask { words: vec![0; len.div_ceil(64)] }
    }

    #[inline]
    pub fn set(&mut self, i: u32) {
        if let Some(w) = self.words.get_mut((i / 64) as usize) {
            *w |= 1u64 << (i % 64);
        }
    }

    #[inline]
    pub fn clear(&mut self, i: u32) {
        if let Some(w) = self.words.get_mut((i / 64) as usize) {
            *w &= !(1u64 << (i % 64));
        }
    }

    #[inline]
    pub fn get(&self, i: u32) -> bool {
        self.words.get((i / 64) as usize).is_some_and(|w| (w >> (i % 64)) & 1 != 0)
    }

    /// Whether any index `a..=b` is set, for ranges of a few words.
    #[inline(always)]
    pub fn any(&self, a: u32, b: u32) -> bool {
        let word = |w: u32| self.words.get(w as usize).copied().unwrap_or(0);
        let (first, last) = (a / 64, b / 64);
        let head = u64::MAX << (a % 64);
        let tail = u64::MAX >> (63 - b % 64);
        if first == last {
            return word(first) & head & tail != 0;
        }
        word(first) & head != 0 || (first + 1..last).any(|w| word(w) != 0) || word(last) & tail != 0
    }
}

/// The SPECK lists, identical on both sides at every step.
#[derive(Clone, Debug)]
pub struct Lists {
    /// List of insignificant pixels (single coefficients), as a mask scanned in index order.
    pub lip: BitMask,
    /// Coefficients found significant in earlier planes (refined in this plane's pass).
    pub lsp: BitMask,
    /// Coefficients found significant in this plane's sorting pass, in the order found.
    pub lsp_new: Vec<u32>,
    /// Insignificant sets by size class (`lis[c]` holds sets of class `c`; `lis[0]` unused).
    pub lis: Vec<Vec<Set>>,
    /// Every coefficient found significant so far, this plane's included, and which words of
    /// it are nonzero (so that a set's siblings are tested in O(1) words, not O(len / 64)).
    sig: BitMask,
    sig_words: BitMask,
    /// Runs of consecutive channels of one length, when the sibling contexts are on (else empty).
    runs: Vec<Run>,
}

impl Lists {
    /// The initial lists: one root per non-empty channel (length-1 channels go to the LIP).
    /// `siblings`: keep what [`Lists::siblings`] needs (else it always answers 0).
    pub fn new(layout: &Layout, siblings: bool) -> Lists {
        let mut runs: Vec<Run> = Vec::new();
        if siblings {
            for &(start, len) in layout.channels.iter().filter(|c| c.1 > 0) {
                if runs.last().is_none_or(|r| r.len != len) {
                    runs.push(Run { start, len });
                }
            }
        }
        let mut lists = Lists {
            lip: BitMask::new(layout.total),
            lsp: BitMask::new(layout.total),
            lsp_new: Vec::new(),
            lis: vec![Vec::new(); CLASSES],
            sig: BitMask::new(if siblings { layout.total } else { 0 }),
            sig_words: BitMask::new(if siblings { layout.total.div_ceil(64) } else { 0 }),
            runs,
        };
        for &(start, len) in &layout.channels {
            match len {
                0 => {}
                1 => lists.lip.set(start),
                _ => {
                    let s = Set { start, len };
                    if let Some(l) = lists.lis.get_mut(s.class()) {
                        l.push(s);
                    }
                }
            }
        }
        lists
    }

    /// Coefficient `i` was found significant in this plane's sorting pass.
    #[inline]
    pub fn found(&mut self, i: u32) {
        self.lsp_new.push(i);
        self.sig.set(i);
        self.sig_words.set(i / 64);
    }

    /// The sibling context of set `s` (a coefficient when `s.len == 1`) of run `run`
    /// ([`Lists::run_of`]), in `0..SIBLING_CTX`, for the significance bits of the LIS sets and
    /// of the halves of split sets.
    ///
    /// The layout puts the signals of a band one after the other (`transform.rs`), so the
    /// channel before a channel of the same length is the same band of the previous PCA signal,
    /// and the same interval there covers the same vertices. Large coefficients cluster on the
    /// same vertices across signals (where the motion is hard to predict from the neighbours),
    /// so each of the up to three previous signals tells, by whether that interval already holds
    /// a significant coefficient, how likely `s` is to be significant: bit k of the context
    /// minus one is signal `j - 1 - k`. 0 when `s` is in the first signal of its band or the
    /// contexts are off. Measured (KG % at 1.21 / 2.68 / 5.74 bpfv, `dms encode --bpfv`): cow
    /// 0.3909 / 0.1481 / 0.0350 -> 0.3847 / 0.1452 / 0.0338, horse-gallop 0.259 / 0.0705 /
    /// 0.0127 -> 0.2506 / 0.0673 / 0.0115, samba 0.1469 / 0.0554 / 0.0168 -> 0.1453 / 0.0549 /
    /// 0.0165; jump's full-quality file 1.0 % smaller; jump decodes about 20 % slower, samba as
    /// fast. With one previous signal cow gained half as much (0.3875 / 0.1466); the same
    /// context on the LIP bits gained cow 0.1 % for a lookup per LIP entry.
    ///
    /// `maybe`: the bits that can be 1, those of the set `s` was split from (`ALL_SIBLINGS` for
    /// an LIS set): a set's siblings lie inside its parent's, and nothing in other channels
    /// changes while a set is split, so a 0 there needs no test.
    #[inline(always)]
    pub fn siblings(&self, run: Run, s: Set, maybe: u8) -> u8 {
        let into = s.start.wrapping_sub(run.start);
        if run.len == 0 || into < run.len {
            return 0;
        }
        let mut ctx = 1;
        let mut back = run.len;
        for k in 0..3 {
            ctx += u8::from(maybe & (1 << k) != 0 && self.any_significant(s.start - back, s.len)) << k;
            back += run.len;
            if back > into {
                break;
            }
        }
        ctx
    }

    /// The run of equal-length channels holding coefficient `i` (`len == 0`: none, or the
    /// sibling contexts are off).
    pub fn run_of(&self, i: u32) -> Run {
        let k = self.runs.partition_point(|r| r.start <= i);
        k.checked_sub(1).and_then(|k| self.runs.get(k)).copied().unwrap_or(Run { start: 0, len: 0 })
    }

    /// Whether `sig` has a coefficient in `start .. start + len` (`len >= 1`): the two end
    /// words of `sig`, and `sig_words` for the words between.
    #[inline(always)]
    fn any_significant(&self, start: u32, len: u32) -> bool {
        let (first, last) = (start / 64, (start + len - 1) / 64);
        if last <= first + 1 {
            return self.sig.any(start, start + len - 1);
        }
        self.sig.any(start, first * 64 + 63) || self.sig.any(last * 64, start + len - 1) || self.sig_words.any(first + 1, last - 1)
    }

    /// End of a plane: the coefficients found significant in it join the refined ones.
    pub fn merge_new(&mut self) {
        for &i in &self.lsp_new {
            self.lsp.set(i);
        }
        self.lsp_new.clear();
    }
}

/// A run of consecutive channels of length `len` from `start` ([`Lists::run_of`]).
#[derive(Clone, Copy, Debug)]
pub struct Run {
    pub start: u32,
    pub len: u32,
}

/// Sibling contexts ([`Lists::siblings`]): none, then three previous signals' bits.
pub const SIBLING_CTX: usize = 9;

/// [`Lists::siblings`]'s `maybe` when nothing is known.
pub const ALL_SIBLINGS: u8 = 0b111;

/// The `maybe` bits for the halves of a set with sibling context `ctx`.
#[inline(always)]
pub fn sibling_bits(ctx: u8) -> u8 {
    ctx.saturating_sub(1)
}

/// What a coded bit means, for a context-adaptive coder (raw coders ignore it). `sib` is the
/// sibling context ([`Lists::siblings`]; always 0 unless [`BitCoder::Siblings`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ctx {
    /// Significance of a coefficient waiting in the LIP since an earlier plane (no sibling
    /// context: it gained cow 0.1 % of KG and cost a run lookup for every LIP entry).
    LipSig,
    /// Significance of a set waiting in the LIS since an earlier plane, by size class.
    LisSig { class: u8, sib: u8 },
    /// Significance of a half just split off a significant set (class 0: a coefficient);
    /// `second`: the second half (coded only when the first half was significant).
    ChildSig { class: u8, second: bool, sib: u8 },
    /// Sign of a newly significant coefficient (1 = negative).
    Sign,
    /// Refinement bit.
    Refine,
}

/// Where the encoder's bits go. One call to [`BitSink::finish_plane`] ends each bit plane.
pub trait BitSink {
    fn put(&mut self, bit: bool, ctx: Ctx);
    /// Ends the current plane: flushes, pads to a byte and returns its bytes.
    fn finish_plane(&mut self) -> Vec<u8>;
    /// Whether the sink codes with sibling contexts (the encoder computes them only then).
    fn siblings(&self) -> bool {
        false
    }
}

/// Where the decoder's bits come from. `None` means the data ended: the pass stops there.
pub trait BitSource {
    fn get(&mut self, ctx: Ctx) -> Option<bool>;
}

/// Raw bits, most significant bit of each byte first.
#[derive(Debug, Default)]
pub struct RawWriter {
    acc: u64,
    n: u32,
    out: Vec<u8>,
    /// Exact number of bits of each finished plane (before padding).
    pub plane_bits: Vec<u64>,
    bits: u64,
}

impl RawWriter {
    pub fn new() -> RawWriter {
        RawWriter::default()
    }
}

impl BitSink for RawWriter {
    #[inline]
    fn put(&mut self, bit: bool, _ctx: Ctx) {
        self.acc = (self.acc << 1) | u64::from(bit);
        self.n += 1;
        if self.n == 64 {
            self.out.extend_from_slice(&self.acc.to_be_bytes());
            self.acc = 0;
            self.n = 0;
            self.bits += 64;
        }
    }

    fn finish_plane(&mut self) -> Vec<u8> {
        if self.n > 0 {
            let bytes = (self.acc << (64 - self.n)).to_be_bytes();
            let used = self.n.div_ceil(8) as usize;
            self.out.extend_from_slice(bytes.get(..used).unwrap_or(&bytes));
        }
        self.plane_bits.push(self.bits + u64::from(self.n));
        self.acc = 0;
        self.n = 0;
        self.bits = 0;
        let cap = self.out.len();
        std::mem::replace(&mut self.out, Vec::with_capacity(cap))
    }
}

/// Reads raw bits from a byte slice, optionally only its first `limit` bits.
#[derive(Debug)]
pub struct RawReader<'a> {
    bytes: &'a [u8],
    /// Bits consumed.
    pos: usize,
    limit: usize,
    /// Next bits, most significant first; `have` of them are valid.
    cache: u64,
    have: u32,
    /// Next byte of `bytes` to load into the cache.
    next: usize,
}

impl<'a> RawReader<'a> {
    /// All bits of `bytes`.
    pub fn new(bytes: &'a [u8]) -> RawReader<'a> {
        RawReader::with_limit(bytes, usize::MAX)
    }

    /// Only the first `bits` bits of `bytes` (for bit-exact truncation tests).
    pub fn with_limit(bytes: &'a [u8], bits: usize) -> RawReader<'a> {
        let limit = bits.min(bytes.len().saturating_mul(8));
        RawReader { bytes, pos: 0, limit, cache: 0, have: 0, next: 0 }
    }

    /// Bits consumed so far (the tests check a decoder reads exactly the encoder's bits).
    #[cfg(test)]
    pub fn position(&self) -> usize {
        self.pos
    }

    #[cold]
    fn refill(&mut self) {
        let rest = self.bytes.get(self.next..).unwrap_or(&[]);
        let mut word = [0u8; 8];
        let n = rest.len().min(8);
        if let (Some(dst), Some(src)) = (word.get_mut(..n), rest.get(..n)) {
            dst.copy_from_slice(src);
        }
        self.cache = u64::from_be_bytes(word);
        self.have = 8 * n as u32;
        self.next += n;
    }
}

impl BitSource for RawReader<'_> {
    #[inline]
    fn get(&mut self, _ctx: Ctx) -> Option<bool> {
        if self.pos >= self.limit {
            return None;
        }
        if self.have == 0 {
            // pos < limit <= 8 * bytes.len(): at least one byte is left.
            self.refill();
        }
        let bit = self.cache >> 63 != 0;
        self.cache <<= 1;
        self.have = self.have.saturating_sub(1);
        self.pos += 1;
        Some(bit)
    }
}

/// Which bit coder a stream uses. All code the same symbols in the same order; the choice is
/// the caller's (it must be known to the decoder: files name it by their [`crate::Coder`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BitCoder {
    /// Raw bits ([`RawWriter`]): the reference, bit-exact truncation, fastest.
    #[default]
    Raw,
    /// The adaptive binary range coder of `entropy.rs` ([`AdaptiveWriter`]): one adaptive
    /// probability per symbol kind and set class, carried from plane to plane; signs raw.
    /// Each plane ends with a coder flush (4 bytes). Measured 5-8% smaller than raw on
    /// decaying multi-channel vectors of 50K-300K coefficients, ~1% at N = 4096 (see
    /// `tests::adaptive_context_gain`). A cut loses the symbols of the last ~4 bytes.
    Adaptive,
    /// [`BitCoder::Adaptive`] with the significance bits of sets also conditioned on the sibling
    /// channels ([`Lists::siblings`]): the default since format 2.1 (container coder 3).
    Siblings,
}

/// The adaptive probabilities, one per context. Both sides start from the same state and
/// update it identically; they persist across planes (planes are decoded in order).
#[derive(Clone, Debug)]
pub struct Models {
    lip: Bit,
    /// By sibling context and class.
    lis: [[Bit; CLASSES]; SIBLING_CTX],
    /// By sibling context, `[first half, second half]` and class.
    child: [[[Bit; CLASSES]; 2]; SIBLING_CTX],
    refine: Bit,
}

impl Default for Models {
    fn default() -> Self {
        Models {
            lip: Bit::default(),
            lis: [[Bit::default(); CLASSES]; SIBLING_CTX],
            child: [[[Bit::default(); CLASSES]; 2]; SIBLING_CTX],
            refine: Bit::default(),
        }
    }
}

impl Models {
    /// The probability for `ctx`, or `None` for a bit coded raw (signs).
    #[inline]
    fn get(&mut self, ctx: Ctx) -> Option<&mut Bit> {
        match ctx {
            Ctx::LipSig => Some(&mut self.lip),
            Ctx::LisSig { class, sib } => self.lis.get_mut(usize::from(sib))?.get_mut(usize::from(class)),
            Ctx::ChildSig { class, second, sib } => {
                self.child.get_mut(usize::from(sib))?.get_mut(usize::from(second))?.get_mut(usize::from(class))
            }
            Ctx::Refine => Some(&mut self.refine),
            Ctx::Sign => None,
        }
    }
}

/// Symbols through the adaptive range coder; one flushed coder per plane.
#[derive(Default)]
pub struct AdaptiveWriter {
    enc: RangeEncoder,
    models: Models,
    /// [`BitCoder::Siblings`] (else [`BitCoder::Adaptive`]).
    pub siblings: bool,
}

impl BitSink for AdaptiveWriter {
    #[inline]
    fn put(&mut self, bit: bool, ctx: Ctx) {
        match self.models.get(ctx) {
            Some(p) => self.enc.bit(p, bit),
            None => self.enc.direct(u32::from(bit), 1),
        }
    }

    fn finish_plane(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.enc).finish()
    }

    fn siblings(&self) -> bool {
        self.siblings
    }
}

/// Decodes one plane's range-coded chunk with the stream's models.
///
/// Embedded: the range decoder looks 4 bytes ahead, so a symbol is trusted only while every
/// byte in its window was present. Once the decoder has had to pad with a missing byte, the
/// next symbol is refused (`None`): every symbol returned is the encoder's.
pub struct AdaptiveReader<'a, 'm> {
    dec: RangeDecoder<'a>,
    models: &'m mut Models,
}

impl<'a, 'm> AdaptiveReader<'a, 'm> {
    pub fn new(bytes: &'a [u8], models: &'m mut Models) -> Self {
        AdaptiveReader { dec: RangeDecoder::new(bytes), models }
    }
}

impl BitSource for AdaptiveReader<'_, '_> {
    #[inline]
    fn get(&mut self, ctx: Ctx) -> Option<bool> {
        if self.dec.overrun() {
            return None;
        }
        Some(match self.models.get(ctx) {
            Some(p) => self.dec.bit(p),
            None => self.dec.direct(1) != 0,
        })
    }
}

#[cfg(test)]
mod tests;
