//! Modes 1-4: a valence-style conquest around focus vertices; new vertices coded by index.

use super::*;

#[derive(Clone, Copy, Debug)]
pub(super) struct Params {
    /// Focus order: first seen first (else lowest index first).
    fifo: bool,
    /// Predict a new vertex as the gate's other end - 1 (else the focus + 1).
    other_minus_one: bool,
}

impl Params {
    pub(super) fn of(mode: u8) -> Self {
        let m = mode.wrapping_sub(1);
        Params { fifo: m & 2 != 0, other_minus_one: m & 1 != 0 }
    }
}

struct Models {
    exists: Bit,
    seen: Vec<Bit>,
    close: Vec<Bit>,
    ear: Vec<Bit>,
    delta: SInt,
    far: SInt,
    far_front: Bit,
    far_label: SInt,
    seed_seen: Bit,
    seed_new: SInt,
    seed_old: SInt,
}

impl Models {
    fn new() -> Self {
        Models {
            exists: Bit::default(),
            seen: vec![Bit::default(); 128],
            close: vec![Bit::default(); 128],
            ear: vec![Bit::default(); 128],
            delta: SInt::default(),
            far: SInt::default(),
            far_front: Bit::default(),
            far_label: SInt::default(),
            seed_seen: Bit::default(),
            seed_new: SInt::default(),
            seed_old: SInt::default(),
        }
    }
}

/// Focus queue: vertices that may have open edges, by index or by first sight.
struct Queue {
    heap: BinaryHeap<Reverse<(u64, u32)>>,
    tick: u64,
    fifo: bool,
}

impl Queue {
    fn push(&mut self, v: u32) {
        self.tick += 1;
        let key = if self.fifo { self.tick } else { v as u64 };
        self.heap.push(Reverse((key, v)));
    }
    fn pop(&mut self) -> Option<u32> {
        self.heap.pop().map(|Reverse((_, v))| v)
    }
}

/// The open gate at focus `v`: (edge record, a, b, whether `v` is `a`).
fn gate(fr: &Front, v: u32) -> Option<(u32, u32, u32, bool)> {
    let r = fr.out_head[v as usize];
    if r != NONE {
        return Some((r, v, fr.open[r as usize].to, true));
    }
    let r = fr.in_head[v as usize];
    (r != NONE).then(|| (r, fr.open[r as usize].from, v, false))
}

/// What the decoder knows about the triangle across gate `a -> b`.
struct Known {
    close: Option<u32>,
    ear: Option<u32>,
    ctx: usize,
    pred: i64,
}

fn known(fr: &Front, p: Params, a: u32, b: u32, focus_is_a: bool) -> Known {
    let before = fr.pred(a, b);
    let after = fr.succ(b, a);
    let hole = before.is_some() && before == after;
    let (focus, other) = if focus_is_a { (a, b) } else { (b, a) };
    let (close, ear) = if focus_is_a { (before, after) } else { (after, before) };
    let deg = |v: u32| (fr.degree[v as usize] as usize).min(7);
    let ctx = (hole as usize) * 64 + deg(focus) * 8 + deg(other);
    let pred = if p.other_minus_one { other as i64 - 1 } else { focus as i64 + 1 };
    Known { close, ear: ear.filter(|_| !hole), ctx, pred }
}

fn clamp(v: i64, n: usize) -> usize {
    v.clamp(0, n as i64 - 1) as usize
}

pub(super) fn encode(n: usize, faces: &[[u32; 3]], p: Params) -> Vec<u8> {
    // Input triangles by directed edge: (from << 32 | to, triangle, third vertex).
    let mut edges: Vec<(u64, u32, u32)> = Vec::with_capacity(3 * faces.len());
    for (i, f) in faces.iter().enumerate() {
        for k in 0..3 {
            let key = (f[k] as u64) << 32 | f[(k + 1) % 3] as u64;
            edges.push((key, i as u32, f[(k + 2) % 3]));
        }
    }
    edges.sort_unstable();
    let mut coded = vec![false; faces.len()];
    let across = |a: u32, b: u32, coded: &[bool]| -> Option<(usize, u32)> {
        let key = (b as u64) << 32 | a as u64;
        let i = edges.partition_point(|e| e.0 < key);
        edges[i..].iter().take_while(|e| e.0 == key).find(|e| !coded[e.1 as usize]).map(|e| (e.1 as usize, e.2))
    };
    let mut fr = Front::new(n, faces.len());
    let mut m = Models::new();
    let mut q = Queue { heap: BinaryHeap::new(), tick: 0, fifo: p.fifo };
    let mut e = Encoder::new();
    let mut next_seed = 0usize;
    let mut last: i64 = -1;
    while fr.faces.len() < faces.len() {
        let Some(v) = q.pop() else {
            while coded[next_seed] {
                next_seed += 1;
            }
            let f = faces[next_seed];
            coded[next_seed] = true;
            for &x in &f {
                let seen = !fr.unseen.contains(x);
                e.bit(&mut m.seed_seen, seen);
                if seen {
                    m.seed_old.encode(&mut e, (x as i64 - last) as i32);
                } else {
                    let r = fr.unseen.rank(clamp(last + 1, n));
                    m.seed_new.encode(&mut e, (fr.unseen.rank(x as usize) as i64 - r as i64) as i32);
                }
                last = x as i64;
            }
            fr.push(f);
            f.iter().for_each(|&x| q.push(x));
            continue;
        };
        while fr.faces.len() < faces.len() {
            let Some((r, a, b, focus_is_a)) = gate(&fr, v) else { break };
            let found = across(a, b, &coded);
            e.bit(&mut m.exists, found.is_some());
            let Some((i, c)) = found else {
                fr.close(r);
                continue;
            };
            coded[i] = true;
            let k = known(&fr, p, a, b, focus_is_a);
            let seen = !fr.unseen.contains(c);
            e.bit(&mut m.seen[k.ctx], seen);
            if !seen {
                let r = fr.unseen.rank(clamp(k.pred, n));
                m.delta.encode(&mut e, (fr.unseen.rank(c as usize) as i64 - r as i64) as i32);
            } else {
                let mut hit = false;
                if let Some(x) = k.close {
                    hit = c == x;
                    e.bit(&mut m.close[k.ctx], hit);
                }
                if let (false, Some(x)) = (hit, k.ear) {
                    hit = c == x;
                    e.bit(&mut m.ear[k.ctx], hit);
                }
                if !hit {
                    let on_front = fr.front.contains(c);
                    e.bit(&mut m.far_front, on_front);
                    if on_front {
                        let r = fr.front.rank(c as usize) as i64 - fr.front.rank(a as usize) as i64;
                        m.far.encode(&mut e, r as i32);
                    } else {
                        m.far_label.encode(&mut e, (c as i64 - a as i64) as i32);
                    }
                }
            }
            fr.push([b, a, c]);
            q.push(c);
        }
    }
    e.finish()
}

pub(super) fn decode(d: &mut Decoder, n: usize, face_count: usize, p: Params) -> Step<Vec<[u32; 3]>> {
    let mut fr = Front::new(n, face_count);
    let mut m = Models::new();
    let mut q = Queue { heap: BinaryHeap::new(), tick: 0, fifo: p.fifo };
    let mut last: i64 = -1;
    let index = |v: i64| -> Step<u32> {
        if (0..n as i64).contains(&v) {
            Ok(v as u32)
        } else {
            Err(format!("vertex index {v} out of range"))
        }
    };
    while fr.faces.len() < face_count {
        if d.overrun() {
            return Err("truncated".into());
        }
        let Some(v) = q.pop() else {
            let mut f = [0u32; 3];
            for x in &mut f {
                *x = if d.bit(&mut m.seed_seen) {
                    index(last + m.seed_old.decode(d) as i64)?
                } else {
                    let r = fr.unseen.rank(clamp(last + 1, n)) as i64 + m.seed_new.decode(d) as i64;
                    usize::try_from(r).ok().and_then(|r| fr.unseen.select(r)).ok_or("seed vertex out of range")?
                };
                last = *x as i64;
            }
            if degenerate(f) {
                return Err("degenerate seed triangle".into());
            }
            fr.push(f);
            f.iter().for_each(|&x| q.push(x));
            continue;
        };
        while fr.faces.len() < face_count {
            let Some((r, a, b, focus_is_a)) = gate(&fr, v) else { break };
            if !d.bit(&mut m.exists) {
                fr.close(r);
                continue;
            }
            let k = known(&fr, p, a, b, focus_is_a);
            let c = if !d.bit(&mut m.seen[k.ctx]) {
                let r = fr.unseen.rank(clamp(k.pred, n)) as i64 + m.delta.decode(d) as i64;
                usize::try_from(r).ok().and_then(|r| fr.unseen.select(r)).ok_or("new vertex out of range")?
            } else {
                let mut c = None;
                if let Some(x) = k.close {
                    c = d.bit(&mut m.close[k.ctx]).then_some(x);
                }
                if let (None, Some(x)) = (c, k.ear) {
                    c = d.bit(&mut m.ear[k.ctx]).then_some(x);
                }
                match c {
                    Some(c) => c,
                    None if d.bit(&mut m.far_front) => {
                        let r = fr.front.rank(a as usize) as i64 + m.far.decode(d) as i64;
                        usize::try_from(r).ok().and_then(|r| fr.front.select(r)).ok_or("front vertex out of range")?
                    }
                    None => index(a as i64 + m.far_label.decode(d) as i64)?,
                }
            };
            let f = [b, a, c];
            if degenerate(f) {
                return Err("degenerate triangle".into());
            }
            fr.push(f);
            q.push(c);
        }
    }
    Ok(fr.faces)
}
