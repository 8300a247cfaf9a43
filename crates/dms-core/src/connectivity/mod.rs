//! Connectivity coding: the triangle list of the mesh, coded against the caller's own vertex
//! numbering (vertex `i` of the output is vertex `i` of the input; nothing is renumbered, since
//! positions are coded elsewhere in the input order and users need that order).
//!
//! # What round-trips
//! [`decode`] returns the same *set of oriented triangles* as was given to [`encode`]: each
//! triangle may come back rotated cyclically (`[a, b, c]` as `[b, c, a]` or `[c, a, b]`, never
//! flipped) and the triangles may come back in a different order. Compare through a canonical
//! rotation (smallest index first) and a sort.
//!
//! # How
//! Both coders grow the decoded surface triangle by triangle and keep its *front*: the decoded
//! directed edges whose twin is not decoded yet (a multiset, so non-manifold edges and
//! inconsistent orientations are just extra open edges). The encoder runs every mode and keeps
//! the shortest stream; the first byte names the mode.
//!
//! - **Sweep** (mode 0), for numberings that grow a surface (meshes written by a traversal,
//!   grids, rings of a tube): vertices are visited in index order and vertex `t` brings the
//!   triangles whose largest index is `t`. They usually form one fan joining `t` to a path of
//!   the front, sent as its anchor (a flag for "the front vertex with the largest index", which
//!   is usually `t - 1`, else how many front vertices have a larger index), its direction
//!   (context: which front neighbour of the anchor is older) and one "goes on" bit per triangle
//!   (context: the valence so far of the vertex it passes). Triangles that attach to no front
//!   edge (a new component, a non-manifold bridge) are sent explicitly, their two other vertices
//!   counted among front vertices or among vertices not used yet. The numbering itself costs
//!   nothing here: it *is* the order of the sweep.
//! - **Traversal** (modes 1-4), for numberings with less structure: a valence-driven conquest in
//!   the spirit of Edgebreaker and Touma-Gotsman. A focus vertex (lowest index first, or first
//!   seen first) is completed by spinning around it across its open edges. The third vertex of
//!   each new triangle is the vertex closing the focus, the one closing the other end of the
//!   gate, another front vertex (counted among front vertices), or a vertex not seen yet: a
//!   signed distance, counted in not-yet-seen vertices only, from a prediction (focus + 1, or
//!   the gate's other end - 1). Contexts: the valences decoded so far of both gate ends.
//!   Components start with an explicit triangle, and so does anything the conquest cannot reach
//!   across an edge (such as the third triangle on an edge).
//!
//! Cost, in bits per triangle: cow 2.03, horse-gallop 4.04, samba 4.67, jump 1.30 (16-bit
//! indices: 48; `xz -9e` of them: 20-26); a random vertex numbering costs 6.8-7.8, close to
//! the log2(n!) bits that the numbering itself carries. The numbers, with timings, come from
//! `cargo test -p dms-core --release --features bench connectivity::tests::real_meshes -- --nocapture`.
//!
//! # Safety on untrusted bytes
//! `n` and `face_count` come from the caller, who bounds them; every allocation is linear in
//! them. The decoder never panics: it checks every index (< `n`), every count (never more than
//! `face_count` triangles), rejects degenerate triangles, streams that end early
//! ([`Decoder::overrun`]) and unknown modes. Garbage that passes these checks decodes to some
//! valid triangle list. Decoding is deterministic and takes O((n + face_count) log n) time,
//! except that finding the twin of an edge scans the open edges at one of its ends (at most 2 on
//! a manifold front; a hostile stream can make them long, so O(face_count^2) in the worst case).

use crate::entropy::{Bit, Decoder, Encoder, SInt, UInt};
use crate::error::FormatError;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

const NONE: u32 = u32::MAX;

/// Stream modes (the first byte).
const MODE_SWEEP: u8 = 0;
/// Traversal modes are `1 + 2 * fifo + other_minus_one`.
const MODE_TRAVERSAL_LAST: u8 = 4;

/// Codes `faces` (indices `< n`, no vertex repeated within a triangle, as
/// [`crate::Sequence::faces`] guarantees). The output is empty when `faces` is.
///
/// # Panics
/// If an index is `>= n` or a triangle repeats a vertex.
pub fn encode(n: usize, faces: &[[u32; 3]]) -> Vec<u8> {
    for f in faces {
        assert!(f.iter().all(|&v| (v as usize) < n), "triangle {f:?} has an index >= {n}");
        assert!(f[0] != f[1] && f[1] != f[2] && f[0] != f[2], "degenerate triangle {f:?}");
    }
    if faces.is_empty() {
        return Vec::new();
    }
    (MODE_SWEEP..=MODE_TRAVERSAL_LAST)
        .map(|mode| encode_mode(n, faces, mode))
        .min_by_key(Vec::len)
        .unwrap_or_default()
}

/// The stream of one mode (faces valid and non-empty).
fn encode_mode(n: usize, faces: &[[u32; 3]], mode: u8) -> Vec<u8> {
    let payload = match mode {
        MODE_SWEEP => sweep::encode(n, faces),
        _ => traversal::encode(n, faces, traversal::Params::of(mode)),
    };
    let mut out = Vec::with_capacity(payload.len() + 1);
    out.push(mode);
    out.extend(payload);
    out
}

/// Decodes `face_count` triangles over `n` vertices (see the module docs for what comes back).
///
/// # Errors
/// [`FormatError`] if the bytes are truncated, name an unknown mode, or decode to an index
/// `>= n`, a degenerate triangle or an impossible step.
pub fn decode(bytes: &[u8], n: usize, face_count: usize) -> Result<Vec<[u32; 3]>, FormatError> {
    if face_count == 0 {
        if !bytes.is_empty() {
            return Err(FormatError::new(0, crate::FormatErrorKind::TrailingBytes(bytes.len() as u64)));
        }
        return Ok(Vec::new());
    }
    let Some((&mode, payload)) = bytes.split_first() else {
        return Err(FormatError::new(0, crate::FormatErrorKind::Truncated { needed: 1 }));
    };
    if n == 0 || n > u32::MAX as usize {
        return Err(FormatError::invalid(0, format!("{face_count} triangles over {n} vertices")));
    }
    let mut d = Decoder::new(payload);
    let faces = match mode {
        MODE_SWEEP => sweep::decode(&mut d, n, face_count),
        1..=MODE_TRAVERSAL_LAST => traversal::decode(&mut d, n, face_count, traversal::Params::of(mode)),
        _ => Err(format!("unknown connectivity mode {mode}")),
    };
    // Offsets count from the start of `bytes`; the range decoder reads ahead up to 4 bytes.
    let at = 1 + d.position() as u64;
    match faces {
        Err(msg) => Err(FormatError::invalid(at, format!("connectivity: {msg}"))),
        Ok(_) if d.overrun() => Err(FormatError::new(at, crate::FormatErrorKind::Truncated { needed: 1 })),
        Ok(f) => Ok(f),
    }
}

type Step<T> = Result<T, String>;

/// A set of vertex indices with order statistics (a Fenwick tree).
struct IndexSet {
    tree: Vec<u32>,
    member: Vec<bool>,
    len: usize,
}

impl IndexSet {
    fn new(n: usize, full: bool) -> Self {
        let tree = (0..=n).map(|i| if full { (i & i.wrapping_neg()) as u32 } else { 0 }).collect();
        IndexSet { tree, member: vec![full; n], len: if full { n } else { 0 } }
    }

    fn contains(&self, v: u32) -> bool {
        self.member[v as usize]
    }

    fn set(&mut self, v: u32, on: bool) {
        let v = v as usize;
        if self.member[v] == on {
            return;
        }
        self.member[v] = on;
        let mut i = v + 1;
        while i < self.tree.len() {
            self.tree[i] = if on { self.tree[i] + 1 } else { self.tree[i] - 1 };
            i += i & i.wrapping_neg();
        }
        self.len = if on { self.len + 1 } else { self.len - 1 };
    }

    /// Members `< v` (`v <= n`).
    fn rank(&self, v: usize) -> usize {
        let mut i = v;
        let mut s = 0;
        while i > 0 {
            s += self.tree[i] as usize;
            i &= i - 1;
        }
        s
    }

    /// The member with `k` members below it, if `k < len`.
    fn select(&self, mut k: usize) -> Option<u32> {
        if k >= self.len {
            return None;
        }
        let mut pos = 0;
        let mut step = (self.tree.len() - 1).checked_ilog2().map_or(0, |b| 1usize << b);
        while step > 0 {
            let nx = pos + step;
            if nx < self.tree.len() && (self.tree[nx] as usize) <= k {
                pos = nx;
                k -= self.tree[nx] as usize;
            }
            step >>= 1;
        }
        Some(pos as u32)
    }
}

/// An open directed edge: decoded, twin not decoded yet. Linked into the out-list of `from`
/// and the in-list of `to` (most recent first).
#[derive(Clone, Copy)]
struct Open {
    from: u32,
    to: u32,
    next_out: u32,
    prev_out: u32,
    next_in: u32,
    prev_in: u32,
}

/// The decoded triangles and their front, mirrored exactly by the encoder.
struct Front {
    faces: Vec<[u32; 3]>,
    degree: Vec<u32>,
    open: Vec<Open>,
    out_head: Vec<u32>,
    in_head: Vec<u32>,
    out_len: Vec<u32>,
    in_len: Vec<u32>,
    /// Vertices with an open edge.
    front: IndexSet,
    /// Vertices in no decoded triangle.
    unseen: IndexSet,
}

impl Front {
    fn new(n: usize, face_count: usize) -> Self {
        Front {
            faces: Vec::with_capacity(face_count),
            degree: vec![0; n],
            open: Vec::with_capacity(3 * face_count),
            out_head: vec![NONE; n],
            in_head: vec![NONE; n],
            out_len: vec![0; n],
            in_len: vec![0; n],
            front: IndexSet::new(n, false),
            unseen: IndexSet::new(n, true),
        }
    }

    /// The open edge `u -> v`, if any (the most recent one).
    fn find(&self, u: u32, v: u32) -> Option<u32> {
        let (u, v) = (u as usize, v as usize);
        if self.out_len[u] <= self.in_len[v] {
            let mut r = self.out_head[u];
            while r != NONE {
                let e = &self.open[r as usize];
                if e.to as usize == v {
                    return Some(r);
                }
                r = e.next_out;
            }
        } else {
            let mut r = self.in_head[v];
            while r != NONE {
                let e = &self.open[r as usize];
                if e.from as usize == u {
                    return Some(r);
                }
                r = e.next_in;
            }
        }
        None
    }

    fn link(&mut self, u: u32, v: u32) {
        let r = self.open.len() as u32;
        let (oh, ih) = (self.out_head[u as usize], self.in_head[v as usize]);
        self.open.push(Open { from: u, to: v, next_out: oh, prev_out: NONE, next_in: ih, prev_in: NONE });
        if oh != NONE {
            self.open[oh as usize].prev_out = r;
        }
        if ih != NONE {
            self.open[ih as usize].prev_in = r;
        }
        self.out_head[u as usize] = r;
        self.in_head[v as usize] = r;
        self.out_len[u as usize] += 1;
        self.in_len[v as usize] += 1;
    }

    fn unlink(&mut self, r: u32) {
        let e = self.open[r as usize];
        if e.prev_out == NONE {
            self.out_head[e.from as usize] = e.next_out;
        } else {
            self.open[e.prev_out as usize].next_out = e.next_out;
        }
        if e.next_out != NONE {
            self.open[e.next_out as usize].prev_out = e.prev_out;
        }
        if e.prev_in == NONE {
            self.in_head[e.to as usize] = e.next_in;
        } else {
            self.open[e.prev_in as usize].next_in = e.next_in;
        }
        if e.next_in != NONE {
            self.open[e.next_in as usize].prev_in = e.prev_in;
        }
        self.out_len[e.from as usize] -= 1;
        self.in_len[e.to as usize] -= 1;
    }

    fn refresh(&mut self, v: u32) {
        let on = self.out_len[v as usize] + self.in_len[v as usize] > 0;
        self.front.set(v, on);
    }

    /// Adds a triangle: each of its edges closes an open twin or opens.
    fn push(&mut self, f: [u32; 3]) {
        for k in 0..3 {
            let (u, v) = (f[k], f[(k + 1) % 3]);
            match self.find(v, u) {
                Some(r) => self.unlink(r),
                None => self.link(u, v),
            }
        }
        for &v in &f {
            self.degree[v as usize] += 1;
            self.unseen.set(v, false);
            self.refresh(v);
        }
        self.faces.push(f);
    }

    /// Closes an open edge that has no triangle on its other side (a border).
    fn close(&mut self, r: u32) {
        let e = self.open[r as usize];
        self.unlink(r);
        self.refresh(e.from);
        self.refresh(e.to);
    }

    /// The head of `u`'s open out-edges whose end is not `except`.
    fn succ(&self, u: u32, except: u32) -> Option<u32> {
        let mut r = self.out_head[u as usize];
        while r != NONE {
            let e = &self.open[r as usize];
            if e.to != except {
                return Some(e.to);
            }
            r = e.next_out;
        }
        None
    }

    /// The head of `u`'s open in-edges whose start is not `except`.
    fn pred(&self, u: u32, except: u32) -> Option<u32> {
        let mut r = self.in_head[u as usize];
        while r != NONE {
            let e = &self.open[r as usize];
            if e.from != except {
                return Some(e.from);
            }
            r = e.next_in;
        }
        None
    }

    /// Front vertices with a larger index than front vertex `v`.
    fn above(&self, v: u32) -> u32 {
        (self.front.len - self.front.rank(v as usize + 1)) as u32
    }
}

fn degenerate(f: [u32; 3]) -> bool {
    f[0] == f[1] || f[1] == f[2] || f[0] == f[2]
}

/// Mode 0: vertices in index order, each bringing the triangles of which it is the largest index.
mod sweep;

/// Modes 1-4: a valence-style conquest around focus vertices; new vertices coded by index.
mod traversal;

#[cfg(test)]
mod tests;
