//! The ATTR section's coding (layout: `docs/format.md`, 2.2a).
//!
//! # Coding (why it is small)
//! Everything is coded in the decoded triangle order, which is a surface traversal, so
//! neighbouring triangles come together:
//! - a UV value is coded once, when a corner first uses it, as the difference from a
//!   prediction: the parallelogram across an edge of the triangle whose other triangle was coded
//!   with the same UVs on it, else the mean of the UVs already known in the triangle, else the
//!   last value coded. Values are integers first: `round(u * 10^d)` or `u * 2^b` for the coarsest
//!   decimal or binary grid that gives every value back bit-exactly (decimal text, as OBJ
//!   exporters write it; quantized exports), or the f32 bits in an order-preserving map,
//!   whichever codes shortest. Nothing is lost either way;
//! - a corner's UV index is one adaptive bit when it is the UV its vertex used last (all but
//!   the seams), else "new" or a choice among the vertex's other UVs;
//! - a label is one adaptive bit when it equals the previous triangle's.

use super::{Attributes, Labels, MaterialLibrary, TexCoords, UvOrigin, MAX_LIBRARY, NONE};
use crate::entropy::{Bit, Decoder, Encoder, UInt};
use crate::error::FormatError;
use crate::sequence::canonical;
use std::collections::HashMap;

const FLAG_UV: u8 = 1;
const FLAG_CORNERS: u8 = 2;
const FLAG_MATERIALS: u8 = 4;
const FLAG_GROUPS: u8 = 8;
/// Some corners have no UV.
const FLAG_UV_GAPS: u8 = 16;
/// UV (0, 0) is the image's top-left corner (glTF), not its bottom-left (OBJ).
const FLAG_TOP_LEFT: u8 = 128;
/// The UV numbers: decimal integers `round(u * 10^d)` (`d` in the next byte), binary ones
/// `u * 2^b` (`b` in the next byte), else f32 bits.
const FLAG_DECIMAL: u8 = 32;
const FLAG_BINARY: u8 = 64;

/// Codes `a` (aligned with `faces`, checked by [`Attributes::check`]) for a decoder whose
/// triangles are `decoded`: the same oriented triangles as `faces`, in the connectivity
/// decoder's order and rotation. The layout is `docs/format.md`, "ATTR".
pub(crate) fn encode(faces: &[[u32; 3]], a: &Attributes, decoded: &[[u32; 3]]) -> Vec<u8> {
    // Integers on a grid are usually much smaller than f32 bits, but not for values like 1/12
    // that need all nine decimal digits: every representation that holds the values exactly
    // is tried, and the shortest kept.
    let values = a.values();
    let grids = [Numbers::grid(values, Numbers::Decimal), Numbers::grid(values, Numbers::Binary)];
    grids
        .into_iter()
        .flatten()
        .map(|g| encode_with(faces, a, decoded, g))
        .fold(encode_with(faces, a, decoded, Numbers::Bits), |best, x| std::cmp::min_by_key(x, best, Vec::len))
}

/// [`encode`] with the UV numbers as `numbers`.
fn encode_with(faces: &[[u32; 3]], a: &Attributes, decoded: &[[u32; 3]], numbers: Numbers) -> Vec<u8> {
    // Where each decoded triangle came from, and how its corners turned.
    let mut at: HashMap<[u32; 3], usize> = HashMap::with_capacity(faces.len());
    for (t, &f) in faces.iter().enumerate() {
        at.entry(canonical(f)).or_insert(t);
    }
    let origin: Vec<Option<(usize, [usize; 3])>> = decoded
        .iter()
        .map(|&d| {
            let t = *at.get(&canonical(d))?;
            let f = faces[t];
            let corner = |v: u32| f.iter().position(|&x| x == v).unwrap_or(0);
            Some((t, [corner(d[0]), corner(d[1]), corner(d[2])]))
        })
        .collect();
    let mut flags = 0u8;
    let mut head = Vec::new();
    if let Some(uv) = &a.uv {
        flags |= FLAG_UV;
        if let TexCoords::PerCorner { corners, .. } = uv {
            flags |= FLAG_CORNERS;
            if corners.iter().flatten().any(|&i| i == NONE) {
                flags |= FLAG_UV_GAPS;
            }
        }
        flags |= match numbers {
            Numbers::Decimal(_) => FLAG_DECIMAL,
            Numbers::Binary(_) => FLAG_BINARY,
            Numbers::Bits => 0,
        };
        if a.uv_origin == UvOrigin::TopLeft {
            flags |= FLAG_TOP_LEFT;
        }
    }
    flags |= if a.materials.is_some() { FLAG_MATERIALS } else { 0 } | if a.groups.is_some() { FLAG_GROUPS } else { 0 };
    head.push(flags);
    head.push(match numbers {
        Numbers::Decimal(d) | Numbers::Binary(d) => d,
        Numbers::Bits => 0,
    });
    let names = |head: &mut Vec<u8>, names: &[&str]| {
        head.extend_from_slice(&(names.len() as u32).to_le_bytes());
        for s in names {
            head.extend_from_slice(&(s.len() as u16).to_le_bytes());
            head.extend_from_slice(s.as_bytes());
        }
    };
    let libraries: Vec<&str> = a.material_libraries.iter().map(|l| l.name.as_str()).collect();
    names(&mut head, &libraries);
    // Each library's text: its length plus one, 0 for none.
    for l in &a.material_libraries {
        let len = l.text.as_ref().map_or(0, |t| t.len() as u32 + 1);
        head.extend_from_slice(&len.to_le_bytes());
        head.extend_from_slice(l.text.as_deref().unwrap_or_default().as_bytes());
    }
    for l in [&a.materials, &a.groups].into_iter().flatten() {
        names(&mut head, &l.names.iter().map(String::as_str).collect::<Vec<_>>());
    }
    let mut e = Encoder::new();
    let mut pred = Predictor::new(numbers);
    let mut model = ValueModel::default();
    match &a.uv {
        Some(TexCoords::PerVertex(v)) => {
            let q: Vec<[u32; 2]> = v.iter().map(|uv| uv.map(|x| numbers.to_int(x))).collect();
            let mut coded = vec![false; v.len()];
            for d in decoded {
                let mut known = d.map(|v| coded[v as usize].then(|| q[v as usize]));
                for j in 0..3 {
                    let i = d[j] as usize;
                    if known[j].is_none() {
                        model.encode(&mut e, q[i], pred.predict(d, &known));
                        (coded[i], known[j], pred.last) = (true, Some(q[i]), q[i]);
                    }
                }
                pred.record(d, &known);
            }
            for (i, _) in coded.iter().enumerate().filter(|(_, c)| !**c) {
                model.encode(&mut e, q[i], pred.last);
                pred.last = q[i];
            }
        }
        Some(TexCoords::PerCorner { values, corners }) => {
            let q: Vec<[u32; 2]> = values.iter().map(|uv| uv.map(|x| numbers.to_int(x))).collect();
            e.direct(values.len() as u32 >> 16, 16);
            e.direct(values.len() as u32 & 0xFFFF, 16);
            let mut corner = CornerModel::new(flags & FLAG_UV_GAPS != 0);
            let mut new_id: Vec<u32> = vec![NONE; values.len()];
            let mut next = 0u32;
            for (d, o) in decoded.iter().zip(&origin) {
                // The three corners' kinds first, then the new values, each predicted from all
                // the triangle's corners known by then.
                let old = std::array::from_fn::<u32, 3, _>(|j| o.map_or(NONE, |(t, c)| corners[t][c[j]]));
                let mut known = [None; 3];
                let mut new = [false; 3];
                for j in 0..3 {
                    let kind = match old[j] {
                        NONE => Corner::None,
                        i if new_id[i as usize] == NONE => Corner::New,
                        i => Corner::Known(new_id[i as usize]),
                    };
                    corner.encode(&mut e, d[j], kind, next);
                    match kind {
                        Corner::None => {}
                        Corner::Known(id) if id < pred.values => known[j] = Some(q[old[j] as usize]),
                        Corner::Known(_) => {}
                        Corner::New => {
                            new_id[old[j] as usize] = next;
                            corner.seen(d[j], next);
                            next += 1;
                            new[j] = true;
                        }
                    }
                }
                for j in (0..3).filter(|&j| new[j]) {
                    let v = q[old[j] as usize];
                    model.encode(&mut e, v, pred.predict(d, &known));
                    (known[j], pred.last) = (Some(v), v);
                    pred.values += 1;
                }
                // A corner that reused a value first sent in this very triangle.
                for j in 0..3 {
                    if known[j].is_none() && old[j] != NONE {
                        known[j] = Some(q[old[j] as usize]);
                    }
                }
                pred.record(d, &known);
            }
        }
        None => {}
    }
    for l in [&a.materials, &a.groups].into_iter().flatten() {
        let mut m = LabelModel::default();
        for o in &origin {
            m.encode(&mut e, o.map_or(NONE, |(t, _)| l.faces[t]));
        }
    }
    head.extend_from_slice(&e.finish());
    head
}

/// Decodes an ATTR payload for the `decoded` triangles of an `n`-vertex mesh.
///
/// # Errors
/// `FormatError` (at `offset`, the payload's file offset) for anything inconsistent: names
/// that run past the payload or are not UTF-8, counts beyond the triangles', an index out of
/// range, a stream that ends early.
pub(crate) fn decode(bytes: &[u8], n: usize, decoded: &[[u32; 3]], offset: u64) -> Result<Attributes, FormatError> {
    let bad = |msg: String| FormatError::invalid(offset, format!("ATTR: {msg}"));
    let mut r = Reader { bytes, pos: 0 };
    let [flags, digits] = r.array().ok_or_else(|| bad("fewer than 2 bytes".into()))?;
    let grid = flags & (FLAG_DECIMAL | FLAG_BINARY);
    // Without UVs, no flag that describes them.
    let valid = (flags & FLAG_UV != 0 || flags & (FLAG_CORNERS | FLAG_UV_GAPS | FLAG_TOP_LEFT | FLAG_DECIMAL | FLAG_BINARY) == 0)
        && grid != FLAG_DECIMAL | FLAG_BINARY
        && digits <= if grid == FLAG_DECIMAL { 9 } else { MAX_BINARY };
    if !valid {
        return Err(bad(format!("flags {flags:#x}, digits {digits}")));
    }
    // At most one name per triangle, plus one: a hostile count cannot make the reader loop
    // beyond the payload either, since every name takes at least its two length bytes.
    let names = |r: &mut Reader| -> Result<Vec<String>, FormatError> {
        let ends = |r: &Reader| bad(format!("a name list runs past the payload (at byte {})", r.pos));
        let count = u32::from_le_bytes(r.array().ok_or_else(|| ends(r))?) as usize;
        if count > decoded.len() + 1 {
            return Err(bad(format!("{count} names for {} triangles", decoded.len())));
        }
        let mut out = Vec::with_capacity(count.min(bytes.len() / 2));
        for _ in 0..count {
            let len = u16::from_le_bytes(r.array().ok_or_else(|| ends(r))?) as usize;
            let s = r.take(len).ok_or_else(|| ends(r))?;
            out.push(std::str::from_utf8(s).map_err(|_| bad("a name that is not UTF-8".into()))?.to_string());
        }
        Ok(out)
    };
    let mut material_libraries: Vec<MaterialLibrary> = names(&mut r)?.into_iter().map(MaterialLibrary::named).collect();
    for l in &mut material_libraries {
        let ends = |r: &Reader| bad(format!("a material library's text runs past the payload (at byte {})", r.pos));
        let len = u32::from_le_bytes(r.array().ok_or_else(|| ends(&r))?) as usize;
        if len > MAX_LIBRARY + 1 {
            return Err(bad(format!("material library {} of {} bytes (at most {MAX_LIBRARY})", l.name, len - 1)));
        }
        if len > 0 {
            let text = r.take(len - 1).ok_or_else(|| ends(&r))?;
            l.text = Some(std::str::from_utf8(text).map_err(|_| bad(format!("material library {} is not UTF-8", l.name)))?.to_string());
        }
    }
    let material_names = if flags & FLAG_MATERIALS != 0 { Some(names(&mut r)?) } else { None };
    let group_names = if flags & FLAG_GROUPS != 0 { Some(names(&mut r)?) } else { None };
    let pos = r.pos;
    let stream = bytes.get(pos..).unwrap_or_default();
    let mut d = Decoder::new(stream);
    let numbers = match flags & (FLAG_DECIMAL | FLAG_BINARY) {
        0 => Numbers::Bits,
        FLAG_DECIMAL => Numbers::Decimal(digits),
        _ => Numbers::Binary(digits),
    };
    let mut pred = Predictor::new(numbers);
    let mut model = ValueModel::default();
    let uv = if flags & FLAG_UV == 0 {
        None
    } else if flags & FLAG_CORNERS == 0 {
        let mut q: Vec<Option<[u32; 2]>> = vec![None; n];
        for t in decoded {
            if t.iter().any(|&v| v as usize >= n) {
                return Err(bad(format!("a triangle {t:?} of {n} vertices")));
            }
            let mut known = t.map(|v| q[v as usize]);
            for j in 0..3 {
                if known[j].is_none() {
                    let v = model.decode(&mut d, pred.predict(t, &known));
                    (q[t[j] as usize], known[j], pred.last) = (Some(v), Some(v), v);
                }
            }
            pred.record(t, &known);
        }
        for x in q.iter_mut().filter(|x| x.is_none()) {
            pred.last = model.decode(&mut d, pred.last);
            *x = Some(pred.last);
        }
        Some(TexCoords::PerVertex(q.iter().map(|v| v.unwrap_or_default().map(|x| numbers.to_float(x))).collect()))
    } else {
        let count = ((d.direct(16) << 16) | d.direct(16)) as usize;
        if count > 3 * decoded.len() {
            return Err(bad(format!("{count} UVs for {} triangles", decoded.len())));
        }
        let mut corner = CornerModel::new(flags & FLAG_UV_GAPS != 0);
        let mut values: Vec<[u32; 2]> = Vec::with_capacity(count);
        let mut corners = Vec::with_capacity(decoded.len());
        let mut next = 0u32;
        for t in decoded {
            if t.iter().any(|&v| v as usize >= n) {
                return Err(bad(format!("a triangle {t:?} of {n} vertices")));
            }
            let mut c = [NONE; 3];
            let mut known = [None; 3];
            let mut new = [false; 3];
            for j in 0..3 {
                match corner.decode(&mut d, t[j], next) {
                    Corner::None => {}
                    Corner::Known(id) => {
                        c[j] = id;
                        known[j] = values.get(id as usize).copied();
                    }
                    Corner::New => {
                        if next as usize >= count {
                            return Err(bad(format!("more than the {count} UVs announced")));
                        }
                        corner.seen(t[j], next);
                        (c[j], new[j]) = (next, true);
                        next += 1;
                    }
                }
            }
            for j in (0..3).filter(|&j| new[j]) {
                let v = model.decode(&mut d, pred.predict(t, &known));
                values.push(v);
                (known[j], pred.last) = (Some(v), v);
                pred.values += 1;
            }
            for j in 0..3 {
                if known[j].is_none() && c[j] != NONE {
                    known[j] = values.get(c[j] as usize).copied();
                }
            }
            pred.record(t, &known);
            corners.push(c);
            if d.overrun() {
                return Err(bad("the UV stream ends early".into()));
            }
        }
        Some(TexCoords::PerCorner { values: values.iter().map(|v| v.map(|x| numbers.to_float(x))).collect(), corners })
    };
    let mut labels = |names: Option<Vec<String>>| -> Result<Option<Labels>, FormatError> {
        let Some(names) = names else { return Ok(None) };
        let mut m = LabelModel::default();
        let mut faces = Vec::with_capacity(decoded.len());
        for _ in decoded {
            let l = m.decode(&mut d);
            if l != NONE && l as usize >= names.len() {
                return Err(bad(format!("label {l} of {}", names.len())));
            }
            faces.push(l);
        }
        Ok(Some(Labels { names, faces }))
    };
    let materials = labels(material_names)?;
    let groups = labels(group_names)?;
    if d.overrun() {
        return Err(bad("the stream ends early".into()));
    }
    let uv_origin = if flags & FLAG_TOP_LEFT != 0 { UvOrigin::TopLeft } else { UvOrigin::BottomLeft };
    let a = Attributes { uv, uv_origin, materials, groups, material_libraries };
    // What the encoder was given passed this check; anything else is not its output.
    a.check(n, decoded).map_err(bad)?;
    Ok(a)
}

/// The payload's plain part, read from the front.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, k: usize) -> Option<&'a [u8]> {
        let s = self.bytes.get(self.pos..self.pos.checked_add(k)?)?;
        self.pos += k;
        Some(s)
    }
    fn array<const K: usize>(&mut self) -> Option<[u8; K]> {
        self.take(K)?.try_into().ok()
    }
}

/// Most fraction bits of the binary grid.
const MAX_BINARY: u8 = 40;

/// How UV numbers become integers: `round(x * 10^d)`, `x * 2^b`, or the f32 bits in an
/// order-preserving map. Grid integers are i32, kept as u32 (wrapping arithmetic).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Numbers {
    Decimal(u8),
    Binary(u8),
    Bits,
}

impl Numbers {
    /// The coarsest grid of this kind (`Decimal(d)` for d in 0..=9, `Binary(b)` for b up to
    /// [`MAX_BINARY`]) that gives every value back bit-exactly, with integers within ±2^30.
    fn grid(values: &[[f32; 2]], kind: fn(u8) -> Numbers) -> Option<Numbers> {
        let most = if kind(0) == Numbers::Decimal(0) { 9 } else { MAX_BINARY };
        (0..=most).map(kind).find(|n| {
            values.iter().flatten().all(|&x| {
                let s = f64::from(x) * n.scale();
                s.abs() < (1u64 << 30) as f64 && n.to_float(n.to_int(x)).to_bits() == x.to_bits()
            })
        })
    }
    fn scale(self) -> f64 {
        match self {
            Numbers::Decimal(d) => 10f64.powi(d.into()),
            Numbers::Binary(b) => 2f64.powi(b.into()),
            Numbers::Bits => 1.0,
        }
    }
    fn to_int(self, x: f32) -> u32 {
        match self {
            Numbers::Bits => {
                // Negative floats reversed below the positive ones.
                let b = x.to_bits();
                if b >> 31 != 0 {
                    !b
                } else {
                    b | 1 << 31
                }
            }
            _ => (f64::from(x) * self.scale()).round() as i64 as i32 as u32,
        }
    }
    fn to_float(self, q: u32) -> f32 {
        match self {
            Numbers::Bits => f32::from_bits(if q >> 31 != 0 { q & !(1 << 31) } else { !q }),
            _ => (f64::from(q as i32) / self.scale()) as f32,
        }
    }
    fn signed(self, q: u32) -> i64 {
        match self {
            Numbers::Bits => i64::from(q),
            _ => i64::from(q as i32),
        }
    }
}

/// Predicts a new UV from the triangle's known corners: across an edge whose other triangle
/// is known with the same UVs on the edge, the parallelogram (a + b - opposite); else the mean
/// of the known corners; else the last value coded.
struct Predictor {
    numbers: Numbers,
    last: [u32; 2],
    /// Values coded so far (per-corner ids below it have their values).
    values: u32,
    /// Per edge (lower vertex first), the UVs at its two ends and at the opposite corner of a
    /// triangle coded on it.
    edges: HashMap<(u32, u32), [[u32; 2]; 3]>,
}

impl Predictor {
    fn new(numbers: Numbers) -> Self {
        Predictor { numbers, last: [0; 2], values: 0, edges: HashMap::new() }
    }

    /// The prediction for a corner of triangle `t` whose UVs are `known` so far.
    fn predict(&self, t: &[u32; 3], known: &[Option<[u32; 2]>; 3]) -> [u32; 2] {
        let s = |q: [u32; 2], c: usize| self.numbers.signed(q[c]);
        let have: Vec<usize> = (0..3).filter(|&j| known[j].is_some()).collect();
        match have[..] {
            [] => self.last,
            [j] => known[j].unwrap_or(self.last),
            [i, j, ..] => {
                let (a, b) = (known[i].unwrap_or_default(), known[j].unwrap_or_default());
                let (lo, hi, qa, qb) = if t[i] < t[j] { (t[i], t[j], a, b) } else { (t[j], t[i], b, a) };
                match self.edges.get(&(lo, hi)) {
                    Some([ea, eb, o]) if *ea == qa && *eb == qb => [0, 1].map(|c| (s(a, c) + s(b, c) - s(*o, c)) as u32),
                    _ => [0, 1].map(|c| (s(a, c) + s(b, c)).div_euclid(2) as u32),
                }
            }
        }
    }

    /// Remembers a coded triangle's edges, where all three corners have UVs.
    fn record(&mut self, t: &[u32; 3], known: &[Option<[u32; 2]>; 3]) {
        let [Some(a), Some(b), Some(c)] = *known else { return };
        let q = [a, b, c];
        for j in 0..3 {
            let (x, y, o) = (j, (j + 1) % 3, (j + 2) % 3);
            let key = if t[x] < t[y] { (t[x], t[y], q[x], q[y]) } else { (t[y], t[x], q[y], q[x]) };
            self.edges.insert((key.0, key.1), [key.2, key.3, q[o]]);
        }
    }
}

/// A UV coded against a prediction: the wrapping differences, zigzagged, per coordinate.
#[derive(Default)]
struct ValueModel {
    coord: [UInt; 2],
}

impl ValueModel {
    fn encode(&mut self, e: &mut Encoder, v: [u32; 2], p: [u32; 2]) {
        for c in 0..2 {
            let r = v[c].wrapping_sub(p[c]) as i32;
            self.coord[c].encode(e, ((r << 1) ^ (r >> 31)) as u32);
        }
    }
    fn decode(&mut self, d: &mut Decoder, p: [u32; 2]) -> [u32; 2] {
        [0, 1].map(|c| {
            let z = self.coord[c].decode(d);
            let r = ((z >> 1) as i32) ^ -((z & 1) as i32);
            p[c].wrapping_add(r as u32)
        })
    }
}

/// What a corner's UV is, in the coding order: none, a value not seen before, or one seen.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Corner {
    None,
    New,
    Known(u32),
}

/// A corner's UV: the vertex's last UV, a new one, one of the vertex's others, or any.
struct CornerModel {
    gaps: bool,
    has: [Bit; 2],
    same: Bit,
    new: [Bit; 2],
    other: Bit,
    which: UInt,
    /// Per vertex, its UV ids, most recent first (vertices off the seams hold one).
    recent: HashMap<u32, Vec<u32>>,
    last_had: bool,
}

impl CornerModel {
    fn new(gaps: bool) -> Self {
        CornerModel {
            gaps,
            has: [Bit::default(); 2],
            same: Bit::default(),
            new: [Bit::default(); 2],
            other: Bit::default(),
            which: UInt::default(),
            recent: HashMap::new(),
            last_had: true,
        }
    }

    fn seen(&mut self, v: u32, id: u32) {
        let r = self.recent.entry(v).or_default();
        if r.first() != Some(&id) {
            r.retain(|&x| x != id);
            r.insert(0, id);
        }
    }

    /// Codes corner `kind` of vertex `v` (ids below `next`); a new value's numbers are the
    /// caller's to code, and to register with [`CornerModel::seen`].
    fn encode(&mut self, e: &mut Encoder, v: u32, kind: Corner, next: u32) {
        if self.gaps {
            e.bit(&mut self.has[self.last_had as usize], kind != Corner::None);
            self.last_had = kind != Corner::None;
        }
        let id = match kind {
            Corner::None => return,
            Corner::New => None,
            Corner::Known(id) => Some(id),
        };
        let recent = self.recent.get(&v);
        let first = recent.and_then(|r| r.first().copied());
        if let Some(first) = first {
            e.bit(&mut self.same, id == Some(first));
            if id == Some(first) {
                return;
            }
        }
        e.bit(&mut self.new[first.is_none() as usize], id.is_none());
        let Some(id) = id else { return };
        let others = recent.map_or(0, |r| r.len() - 1);
        let pos = recent.and_then(|r| r.iter().skip(1).position(|&x| x == id));
        if others > 0 {
            e.bit(&mut self.other, pos.is_some());
        }
        match pos {
            Some(k) => self.which.encode(e, k as u32),
            None => e.direct(id, bits(next)),
        }
        self.seen(v, id);
    }

    /// The decoder's side of [`CornerModel::encode`]: `next` is the count of values so far.
    fn decode(&mut self, d: &mut Decoder, v: u32, next: u32) -> Corner {
        if self.gaps {
            let had = d.bit(&mut self.has[self.last_had as usize]);
            self.last_had = had;
            if !had {
                return Corner::None;
            }
        }
        let recent = self.recent.get(&v);
        let first = recent.and_then(|r| r.first().copied());
        if let Some(first) = first {
            if d.bit(&mut self.same) {
                return Corner::Known(first);
            }
        }
        if d.bit(&mut self.new[first.is_none() as usize]) {
            return Corner::New;
        }
        let others = recent.map_or(0, |r| r.len() - 1);
        let id = if others > 0 && d.bit(&mut self.other) {
            let k = self.which.decode(d) as usize;
            match recent.and_then(|r| r.get(1 + k)) {
                Some(&id) => id,
                // Hostile: no such entry. "No UV" keeps the decoder bounded and consistent.
                None => return Corner::None,
            }
        } else {
            let id = d.direct(bits(next));
            if id >= next {
                return Corner::None;
            }
            id
        };
        self.seen(v, id);
        Corner::Known(id)
    }
}

/// Bits that hold any id below `next`.
fn bits(next: u32) -> u32 {
    32 - next.saturating_sub(1).leading_zeros()
}

/// A face label: same as the previous face's, or coded (label + 1, so [`NONE`] is 0).
#[derive(Default)]
struct LabelModel {
    same: Bit,
    label: UInt,
    last: u32,
}

impl LabelModel {
    fn encode(&mut self, e: &mut Encoder, l: u32) {
        e.bit(&mut self.same, l == self.last);
        if l != self.last {
            self.label.encode(e, l.wrapping_add(1));
            self.last = l;
        }
    }
    fn decode(&mut self, d: &mut Decoder) -> u32 {
        if !d.bit(&mut self.same) {
            self.last = self.label.decode(d).wrapping_sub(1);
        }
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 x 4 grid of quads (two triangles each) with per-corner UVs split along a seam.
    fn grid() -> (usize, Vec<[u32; 3]>, Attributes) {
        let w = 5u32;
        let mut faces = Vec::new();
        for y in 0..4 {
            for x in 0..4 {
                let a = y * w + x;
                faces.push([a, a + 1, a + w + 1]);
                faces.push([a, a + w + 1, a + w]);
            }
        }
        // UV per vertex, except that column x = 2 has a second UV used by the faces right of it.
        let mut values: Vec<[f32; 2]> = (0..25).map(|i| [(i % 5) as f32 * 0.25, (i / 5) as f32 * 0.125]).collect();
        let seam: Vec<u32> = (0..5).map(|y| y * w + 2).collect();
        for (k, _) in seam.iter().enumerate() {
            values.push([0.6, k as f32 * 0.1 + 0.05]);
        }
        let corners = faces
            .iter()
            .map(|f| {
                let right = f.iter().any(|&v| v % w > 2);
                f.map(|v| if right && v % w == 2 { 25 + v / w } else { v })
            })
            .collect();
        let labels = Labels { names: vec!["a".into(), "b".into()], faces: (0..32).map(|t| (t / 12).min(1)).collect() };
        let mut groups = Labels { names: vec!["g".into()], faces: vec![0; 32] };
        groups.faces[0] = NONE;
        let a = Attributes {
            uv: Some(TexCoords::PerCorner { values, corners }),
            uv_origin: UvOrigin::TopLeft,
            materials: Some(labels),
            groups: Some(groups),
            material_libraries: vec![
                MaterialLibrary::named("grid.mtl"),
                MaterialLibrary { name: "lib/skin.mtl".into(), text: Some("newmtl a\nmap_Kd -s 1 1 1 tex/a b.png\n".into()) },
            ],
        };
        (25, faces, a)
    }

    /// A triangle from its smallest vertex, its corners' UV bits, its material and group.
    type Keyed = ([u32; 3], Vec<[u32; 2]>, String, String);

    /// What a triangle looks like with its attributes: comparable across orders and rotations.
    fn keyed(faces: &[[u32; 3]], a: &Attributes) -> Vec<Keyed> {
        let values = a.values();
        let mut out: Vec<_> = faces
            .iter()
            .enumerate()
            .map(|(t, f)| {
                let m = (0..3).min_by_key(|&k| f[k]).unwrap();
                let uv = |j: usize| match &a.uv {
                    Some(TexCoords::PerVertex(v)) => v[f[j] as usize].map(f32::to_bits),
                    Some(TexCoords::PerCorner { corners, .. }) => match corners[t][j] {
                        NONE => [NONE; 2],
                        i => values[i as usize].map(f32::to_bits),
                    },
                    None => [0; 2],
                };
                let name = |l: &Option<Labels>| {
                    l.as_ref().map_or(String::new(), |l| match l.faces[t] {
                        NONE => "-".into(),
                        i => l.names[i as usize].clone(),
                    })
                };
                (canonical(*f), (0..3).map(|k| uv((m + k) % 3)).collect(), name(&a.materials), name(&a.groups))
            })
            .collect();
        out.sort();
        out
    }

    fn round_trip(n: usize, faces: &[[u32; 3]], a: &Attributes) -> (Vec<u8>, Attributes, Vec<[u32; 3]>) {
        a.check(n, faces).unwrap();
        let conn = crate::connectivity::encode(n, faces);
        let decoded = crate::connectivity::decode(&conn, n, faces.len()).unwrap();
        let bytes = encode(faces, a, &decoded);
        let back = decode(&bytes, n, &decoded, 0).unwrap();
        back.check(n, &decoded).unwrap();
        assert_eq!(keyed(faces, a), keyed(&decoded, &back));
        assert_eq!(back.material_libraries, a.material_libraries);
        (bytes, back, decoded)
    }

    #[test]
    fn per_corner_uvs_and_labels_survive_the_connectivity_order() {
        let (n, faces, a) = grid();
        let (bytes, back, _) = round_trip(n, &faces, &a);
        let Some(TexCoords::PerCorner { values, .. }) = &back.uv else { panic!("{:?}", back.uv) };
        assert_eq!(values.len(), 30);
        // Raw, 30 UVs of 8 bytes and 96 corners of 4 bytes are 624 bytes.
        assert!(bytes.len() < 312, "{} bytes", bytes.len());
    }

    #[test]
    fn per_vertex_uvs_gaps_and_unused_vertices() {
        let (n, faces, mut a) = grid();
        a.uv = Some(TexCoords::PerVertex((0..n + 2).map(|i| [i as f32 * 0.1, -(i as f32) / 3.0]).collect()));
        round_trip(n + 2, &faces, &a);
        let (n, faces, mut a) = grid();
        if let Some(TexCoords::PerCorner { corners, .. }) = &mut a.uv {
            corners[3] = [NONE; 3];
            corners[7][1] = NONE;
        }
        round_trip(n, &faces, &a);
    }

    #[test]
    fn values_stay_bit_exact_in_both_number_modes() {
        let (n, faces, mut a) = grid();
        // Decimal text (3 digits) and values no decimal grid holds (thirds, -0.0, tiny).
        for values in [vec![[0.125f32, 0.333]; 30], (0..30).map(|i| [i as f32 / 3.0, if i == 4 { -0.0 } else { 1e-30 * i as f32 }]).collect()] {
            if let Some(TexCoords::PerCorner { values: v, .. }) = &mut a.uv {
                *v = values.clone();
            }
            round_trip(n, &faces, &a);
        }
        let grid = |v: &[[f32; 2]], kind| Numbers::grid(v, kind);
        assert_eq!(grid(&[[0.125, 0.333]], Numbers::Decimal), Some(Numbers::Decimal(3)));
        assert_eq!(grid(&[[0.125, 0.75]], Numbers::Binary), Some(Numbers::Binary(3)));
        assert_eq!(grid(&[[1e-30, 0.0]], Numbers::Decimal), None);
        assert_eq!(grid(&[[-0.0, 0.0]], Numbers::Binary), None);
    }

    #[test]
    fn check_names_what_does_not_fit() {
        let (n, faces, mut a) = grid();
        a.materials.as_mut().unwrap().faces[5] = 9;
        assert!(a.check(n, &faces).unwrap_err().contains("triangle 5 has material 9"));
        let (n, faces, a) = grid();
        assert!(a.check(n, &faces[1..]).unwrap_err().contains("UV corners for 32 triangles"));
    }

    #[test]
    fn hostile_payloads_are_refused_or_bounded() {
        let (n, faces, a) = grid();
        let (bytes, _, decoded) = round_trip(n, &faces, &a);
        for cut in 0..bytes.len() {
            let _ = decode(&bytes[..cut], n, &decoded, 0);
        }
        let mut rng = dms_e2e::Rng(1);
        for _ in 0..2000 {
            let mut b = bytes.clone();
            let s = rng.next_u64();
            let i = (s as usize) % b.len();
            b[i] ^= 1 << (s >> 61);
            if let Ok(back) = decode(&b, n, &decoded, 0) {
                assert!(back.check(n, &decoded).is_ok());
            }
        }
        // A name count far beyond the triangles.
        let mut b = vec![0u8, 0];
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode(&b, n, &decoded, 0).unwrap_err().to_string().contains("names"));
    }
}
