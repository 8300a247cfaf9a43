//! Adaptive binary range coding: the entropy coder behind side info, the PCA coefficient coder
//! and connectivity.
//!
//! Based on: the LZMA range coder (I. Pavlov, 1998-2008: 11-bit probabilities, shift-5
//! adaptation, carry propagation through a cached byte), and CABAC-style binarization of
//! integers (an adaptive bit-length class, then adaptive top mantissa bits, then raw bits).
//!
//! The decoder is safe on untrusted bytes: reading past the end yields zero bytes (the encoder's
//! flush makes a correct stream decodable without them) and sets [`Decoder::overrun`], so the
//! caller can reject a truncated section instead of trusting what it decoded.

const PROB_BITS: u32 = 11;
const PROB_ONE: u16 = 1 << PROB_BITS;
const MOVE_BITS: u32 = 5;
const TOP: u32 = 1 << 24;

/// The adaptive probability that the next bit is 0, in units of 2^-11.
#[derive(Clone, Copy, Debug)]
pub struct Bit(u16);

impl Default for Bit {
    fn default() -> Self {
        Bit(PROB_ONE / 2)
    }
}

/// Range encoder writing to a growing buffer.
pub struct Encoder {
    low: u64,
    range: u32,
    cache: u8,
    cache_size: u64,
    out: Vec<u8>,
}

impl Default for Encoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Encoder {
    pub fn new() -> Self {
        Encoder { low: 0, range: u32::MAX, cache: 0, cache_size: 1, out: Vec::new() }
    }

    fn shift_low(&mut self) {
        if (self.low as u32) < 0xFF00_0000 || (self.low >> 32) != 0 {
            let carry = (self.low >> 32) as u8;
            let mut temp = self.cache;
            loop {
                self.out.push(temp.wrapping_add(carry));
                temp = 0xFF;
                self.cache_size -= 1;
                if self.cache_size == 0 {
                    break;
                }
            }
            self.cache = ((self.low >> 24) & 0xFF) as u8;
        }
        self.cache_size += 1;
        self.low = (self.low & 0x00FF_FFFF) << 8;
    }

    /// Codes one bit with an adaptive probability.
    #[inline]
    pub fn bit(&mut self, p: &mut Bit, bit: bool) {
        let bound = (self.range >> PROB_BITS) * p.0 as u32;
        if !bit {
            self.range = bound;
            p.0 += (PROB_ONE - p.0) >> MOVE_BITS;
        } else {
            self.low += bound as u64;
            self.range -= bound;
            p.0 -= p.0 >> MOVE_BITS;
        }
        while self.range < TOP {
            self.range <<= 8;
            self.shift_low();
        }
    }

    /// Codes the low `n` bits of `v` (most significant first) with probability 1/2 each.
    pub fn direct(&mut self, v: u32, n: u32) {
        for i in (0..n).rev() {
            self.range >>= 1;
            if (v >> i) & 1 != 0 {
                self.low += self.range as u64;
            }
            while self.range < TOP {
                self.range <<= 8;
                self.shift_low();
            }
        }
    }

    /// Flushes and returns the coded bytes.
    pub fn finish(mut self) -> Vec<u8> {
        for _ in 0..5 {
            self.shift_low();
        }
        // The first byte of an LZMA-style stream is always 0: drop it (the decoder assumes it).
        self.out.remove(0);
        self.out
    }
}

/// Range decoder over a byte slice.
pub struct Decoder<'a> {
    data: &'a [u8],
    pos: usize,
    range: u32,
    code: u32,
    overrun: bool,
}

impl<'a> Decoder<'a> {
    pub fn new(data: &'a [u8]) -> Self {
        let mut d = Decoder { data, pos: 0, range: u32::MAX, code: 0, overrun: false };
        for _ in 0..4 {
            d.code = (d.code << 8) | d.next_byte() as u32;
        }
        d
    }

    #[inline]
    fn next_byte(&mut self) -> u8 {
        match self.data.get(self.pos) {
            Some(&b) => {
                self.pos += 1;
                b
            }
            None => {
                self.overrun = true;
                0
            }
        }
    }

    /// True if decoding needed bytes beyond the end of the data: what followed is unreliable.
    /// A correct stream of the encoder's needs at most its own bytes.
    pub fn overrun(&self) -> bool {
        self.overrun
    }

    /// Bytes consumed so far.
    pub fn position(&self) -> usize {
        self.pos
    }

    #[inline]
    pub fn bit(&mut self, p: &mut Bit) -> bool {
        let bound = (self.range >> PROB_BITS) * p.0 as u32;
        let bit = if self.code < bound {
            self.range = bound;
            p.0 += (PROB_ONE - p.0) >> MOVE_BITS;
            false
        } else {
            self.code -= bound;
            self.range -= bound;
            p.0 -= p.0 >> MOVE_BITS;
            true
        };
        while self.range < TOP {
            self.range <<= 8;
            self.code = (self.code << 8) | self.next_byte() as u32;
        }
        bit
    }

    pub fn direct(&mut self, n: u32) -> u32 {
        let mut v = 0u32;
        for _ in 0..n {
            self.range >>= 1;
            // Branch-free: direct bits are 50/50 (signs), so a branch on them mispredicts half
            // the time.
            let b = u32::from(self.code >= self.range);
            self.code -= self.range & b.wrapping_neg();
            v = (v << 1) | b;
            while self.range < TOP {
                self.range <<= 8;
                self.code = (self.code << 8) | self.next_byte() as u32;
            }
        }
        v
    }
}

/// Adaptive model for unsigned integers up to 32 bits: the bit length (0..=32) through a 6-level
/// bit tree, then up to `MANTISSA_CTX` adaptive mantissa bits below the leading one, then raw
/// bits. Small values cost few bits; the first mantissa bits capture the shape of the
/// distribution within a length class.
#[derive(Clone)]
pub struct UInt {
    length: [Bit; 64],
    mantissa: [[Bit; 1 << MANTISSA_CTX]; 33],
}

const MANTISSA_CTX: usize = 2;

impl Default for UInt {
    fn default() -> Self {
        UInt { length: [Bit::default(); 64], mantissa: [[Bit::default(); 1 << MANTISSA_CTX]; 33] }
    }
}

impl UInt {
    pub fn encode(&mut self, e: &mut Encoder, v: u32) {
        let len = 32 - v.leading_zeros();
        let mut node = 1usize;
        for i in (0..6).rev() {
            let b = (len >> i) & 1 != 0;
            e.bit(&mut self.length[node], b);
            node = (node << 1) | b as usize;
        }
        if len > 1 {
            let rest = len - 1; // bits below the leading one
            let ctx_bits = rest.min(MANTISSA_CTX as u32);
            let mut node = 1usize;
            for i in 0..ctx_bits {
                let b = (v >> (rest - 1 - i)) & 1 != 0;
                e.bit(&mut self.mantissa[len as usize][node], b);
                node = (node << 1) | b as usize;
            }
            e.direct(v, rest - ctx_bits);
        }
    }

    pub fn decode(&mut self, d: &mut Decoder) -> u32 {
        let mut node = 1usize;
        for _ in 0..6 {
            let b = d.bit(&mut self.length[node]);
            node = (node << 1) | b as usize;
        }
        let len = (node - 64) as u32;
        let len = len.min(32);
        if len == 0 {
            return 0;
        }
        let mut v = 1u32;
        if len > 1 {
            let rest = len - 1;
            let ctx_bits = rest.min(MANTISSA_CTX as u32);
            let mut node = 1usize;
            for _ in 0..ctx_bits {
                let b = d.bit(&mut self.mantissa[len as usize][node]);
                node = (node << 1) | b as usize;
                v = (v << 1) | b as u32;
            }
            let raw = rest - ctx_bits;
            if raw > 0 {
                v = (v << raw) | d.direct(raw);
            }
        }
        v
    }
}

/// Adaptive model for signed integers: zero flag, sign, then |v| - 1 through [`UInt`].
#[derive(Clone, Default)]
pub struct SInt {
    zero: Bit,
    sign: Bit,
    mag: UInt,
}

impl SInt {
    pub fn encode(&mut self, e: &mut Encoder, v: i32) {
        e.bit(&mut self.zero, v != 0);
        if v != 0 {
            e.bit(&mut self.sign, v < 0);
            self.mag.encode(e, v.unsigned_abs() - 1);
        }
    }

    pub fn decode(&mut self, d: &mut Decoder) -> i32 {
        if !d.bit(&mut self.zero) {
            return 0;
        }
        let neg = d.bit(&mut self.sign);
        let m = self.mag.decode(d).wrapping_add(1);
        // |v| <= 2^31 fits i32 only for the negative side: saturate hostile input.
        let m = m.min(i32::MAX as u32) as i32;
        if neg {
            -m
        } else {
            m
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dms_e2e::Rng;

    #[test]
    fn bits_roundtrip_and_compress_skewed() {
        let mut s = Rng(1);
        let bits: Vec<bool> = (0..20000).map(|_| s.next_u64().is_multiple_of(10)).collect();
        let mut e = Encoder::new();
        let mut p = Bit::default();
        for &b in &bits {
            e.bit(&mut p, b);
        }
        let out = e.finish();
        // Entropy of p = 0.1 is 0.469 bits: 20000 bits -> ~1173 bytes.
        assert!(out.len() < 1260, "{} bytes", out.len());
        let mut d = Decoder::new(&out);
        let mut p = Bit::default();
        for &b in &bits {
            assert_eq!(d.bit(&mut p), b);
        }
        assert!(!d.overrun());
    }

    #[test]
    fn integers_roundtrip_extremes() {
        let mut s = Rng(7);
        let mut vals: Vec<i32> = (0..5000).map(|_| (s.next_u64() as i64 % 2001 - 1000) as i32).collect();
        vals.extend([0, 1, -1, i32::MAX, i32::MIN + 1, 1 << 30, -(1 << 30)]);
        let uvals: Vec<u32> = vec![0, 1, 2, 3, 255, 256, u32::MAX, u32::MAX - 1, 1 << 31];
        let mut e = Encoder::new();
        let mut m = SInt::default();
        let mut um = UInt::default();
        for &v in &vals {
            m.encode(&mut e, v);
        }
        for &v in &uvals {
            um.encode(&mut e, v);
        }
        e.direct(0x2a5, 10);
        let out = e.finish();
        let mut d = Decoder::new(&out);
        let mut m = SInt::default();
        let mut um = UInt::default();
        for &v in &vals {
            assert_eq!(m.decode(&mut d), v);
        }
        for &v in &uvals {
            assert_eq!(um.decode(&mut d), v);
        }
        assert_eq!(d.direct(10), 0x2a5);
        assert!(!d.overrun());
    }

    #[test]
    fn empty_and_garbage_never_panic() {
        let out = Encoder::new().finish();
        assert_eq!(out.len(), 4);
        let mut s = Rng(3);
        for len in 0..64 {
            let data: Vec<u8> = (0..len).map(|_| s.next_u64() as u8).collect();
            let mut d = Decoder::new(&data);
            let mut m = SInt::default();
            for _ in 0..100 {
                m.decode(&mut d);
            }
            assert!(len > 40 || d.overrun());
        }
    }
}
