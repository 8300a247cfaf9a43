//! Mode 0: vertices in index order, each bringing the triangles of which it is the largest index.

use super::*;

#[derive(Default)]
struct Models {
    more: [Bit; 3],
    explicit: [Bit; 3],
    top: [Bit; 24],
    anchor: [UInt; 2],
    backward: [Bit; 6],
    more_fan: [Bit; 16],
    ex_front: [Bit; 2],
    ex_float: [Bit; 2],
    ex_front_d: UInt,
    ex_float_d: UInt,
    ex_label: UInt,
}

/// The member of `set` with `skip` members between it and rank `top` (exclusive).
fn below(set: &IndexSet, top: usize, skip: u32) -> Option<u32> {
    top.checked_sub(skip as usize)?.checked_sub(1).and_then(|k| set.select(k))
}

fn anchor_ctx(fr: &Front, t: u32, ops: usize, last_zero: bool) -> usize {
    let prev_on_front = t > 0 && fr.front.contains(t - 1);
    let deg = if prev_on_front { 1 + (fr.degree[t as usize - 1] as usize).min(4) } else { 0 };
    (ops > 0) as usize + 2 * last_zero as usize + 4 * deg
}

/// Fans usually run towards the older front neighbour of the anchor.
fn dir_ctx(fr: &Front, anchor: u32, last_back: usize) -> usize {
    let side = match (fr.succ(anchor, NONE), fr.pred(anchor, NONE)) {
        (Some(s), Some(p)) => 1 + (s < p) as usize,
        _ => 0,
    };
    side * 2 + last_back
}


/// The fan of triangles `[a(i+1), a(i), t]` along the front from `a(0) = anchor` (forward:
/// following open out-edges, else open in-edges), on the front as it was before the fan.
/// After each triangle, `more(context)` says whether the fan goes on; it stops by itself when
/// it is back at the anchor. At most `limit` triangles.
fn fan(
    fr: &Front,
    anchor: u32,
    backward: bool,
    t: u32,
    limit: usize,
    mut more: impl FnMut(usize) -> bool,
) -> Step<Vec<[u32; 3]>> {
    let mut out = Vec::new();
    let mut cur = anchor;
    loop {
        let f = if backward {
            let p = fr.pred(cur, NONE).ok_or("fan runs off the front")?;
            let f = [cur, p, t];
            cur = p;
            f
        } else {
            let q = fr.succ(cur, NONE).ok_or("fan runs off the front")?;
            let f = [q, cur, t];
            cur = q;
            f
        };
        if degenerate(f) || out.len() == limit {
            return Err("bad fan".into());
        }
        out.push(f);
        if cur == anchor {
            return Ok(out);
        }
        let ctx = (fr.degree[cur as usize] as usize).min(7) * 2 + (out.len() > 1) as usize;
        if !more(ctx) {
            return Ok(out);
        }
    }
}

pub(super) fn encode(n: usize, faces: &[[u32; 3]]) -> Vec<u8> {
    // Triangles by largest index, rotated to [x, y, t], sorted within a group.
    let mut group: Vec<[u32; 3]> = faces
        .iter()
        .map(|f| {
            let k = (0..3).max_by_key(|&k| f[k]).unwrap_or(0);
            [f[(k + 1) % 3], f[(k + 2) % 3], f[k]]
        })
        .collect();
    group.sort_unstable_by_key(|f| [f[2], f[0], f[1]]);
    let mut coded = vec![false; group.len()];
    let mut fr = Front::new(n, faces.len());
    let mut m = Models::default();
    let mut e = Encoder::new();
    let mut last_back = 0usize;
    let mut last_zero = true;
    let mut lo = 0usize;
    'sweep: for t in 0..n as u32 {
        let hi = lo + group[lo..].iter().take_while(|f| f[2] == t).count();
        let g = &group[lo..hi];
        let done = &mut coded[lo..hi];
        lo = hi;
        // The uncoded triangle [x, y, t] of this group.
        let find = |x: u32, y: u32, done: &[bool]| -> Option<usize> {
            let i = g.partition_point(|f| (f[0], f[1]) < (x, y));
            (i..g.len()).take_while(|&i| (g[i][0], g[i][1]) == (x, y)).find(|&i| !done[i])
        };
        let mut ops = 0usize;
        loop {
            if fr.faces.len() == faces.len() {
                break 'sweep;
            }
            let more = done.iter().any(|d| !d);
            e.bit(&mut m.more[ops.min(2)], more);
            if !more {
                break;
            }
            // Fan chains: the triangle after i going forward is [succ(x), x, t], going
            // backward [y, pred(y), t]; chain lengths by memoised walks (cycles allowed).
            let mut best: Option<(usize, u32, u32, bool)> = None; // (k, above, anchor, backward)
            for backward in [false, true] {
                let next = |i: usize| -> Option<usize> {
                    let [x, y, _] = g[i];
                    let j = if backward { find(y, fr.pred(y, NONE)?, done)? } else { find(fr.succ(x, NONE)?, x, done)? };
                    Some(j)
                };
                let mut len = vec![0usize; g.len()];
                let mut on_path = vec![false; g.len()];
                for i0 in 0..g.len() {
                    if done[i0] || len[i0] > 0 {
                        continue;
                    }
                    let mut path = vec![i0];
                    on_path[i0] = true;
                    let mut tail = 0;
                    let mut cycle_at = None;
                    while let Some(j) = next(*path.last().unwrap_or(&i0)) {
                        if on_path[j] {
                            cycle_at = path.iter().position(|&p| p == j);
                            break;
                        }
                        if len[j] > 0 {
                            tail = len[j];
                            break;
                        }
                        on_path[j] = true;
                        path.push(j);
                    }
                    let cut = match cycle_at {
                        Some(c) => {
                            let cl = path.len() - c;
                            for &p in &path[c..] {
                                len[p] = cl;
                            }
                            tail = cl;
                            c
                        }
                        None => path.len(),
                    };
                    for &p in path[..cut].iter().rev() {
                        tail += 1;
                        len[p] = tail;
                    }
                    for &p in &path {
                        on_path[p] = false;
                    }
                }
                for i in 0..g.len() {
                    let [x, y, _] = g[i];
                    // A chain starts at i if the decoder's first step from the anchor lands on i.
                    let (anchor, ok) = if backward {
                        (x, fr.pred(x, NONE) == Some(y))
                    } else {
                        (y, fr.succ(y, NONE) == Some(x))
                    };
                    if done[i] || !ok {
                        continue;
                    }
                    let (k, a) = (len[i], fr.above(anchor));
                    let better = match best {
                        None => true,
                        Some((bk, ba, ..)) => k > bk || (k == bk && a < ba),
                    };
                    if better {
                        best = Some((k, a, anchor, backward));
                    }
                }
            }
            let c = ops.min(2);
            e.bit(&mut m.explicit[c], best.is_none());
            match best {
                Some((k, above, anchor, backward)) => {
                    e.bit(&mut m.top[anchor_ctx(&fr, t, ops, last_zero)], above > 0);
                    if above > 0 {
                        m.anchor[(ops > 0) as usize].encode(&mut e, above - 1);
                    }
                    last_zero = above == 0;
                    e.bit(&mut m.backward[dir_ctx(&fr, anchor, last_back)], backward);
                    last_back = backward as usize;
                    let mut left = k;
                    let fan = fan(&fr, anchor, backward, t, k, |c| {
                        left -= 1;
                        e.bit(&mut m.more_fan[c], left > 0);
                        left > 0
                    })
                    .unwrap_or_default();
                    for f in fan {
                        if let Some(j) = find(f[0], f[1], done) {
                            done[j] = true;
                        }
                        fr.push(f);
                    }
                }
                None => {
                    let Some(i) = done.iter().position(|d| !d) else { break };
                    let f = g[i];
                    for (j, &v) in f[..2].iter().enumerate() {
                        let on_front = fr.front.contains(v);
                        e.bit(&mut m.ex_front[j], on_front);
                        if on_front {
                            m.ex_front_d.encode(&mut e, fr.above(v));
                            continue;
                        }
                        let floating = fr.unseen.contains(v);
                        e.bit(&mut m.ex_float[j], floating);
                        if floating {
                            let d = fr.unseen.rank(t as usize) - 1 - fr.unseen.rank(v as usize);
                            m.ex_float_d.encode(&mut e, d as u32);
                        } else {
                            m.ex_label.encode(&mut e, t - 1 - v);
                        }
                    }
                    done[i] = true;
                    fr.push(f);
                }
            }
            ops += 1;
        }
    }
    debug_assert_eq!(fr.faces.len(), faces.len());
    e.finish()
}

pub(super) fn decode(d: &mut Decoder, n: usize, face_count: usize) -> Step<Vec<[u32; 3]>> {
    let mut fr = Front::new(n, face_count);
    let mut m = Models::default();
    let mut last_back = 0usize;
    let mut last_zero = true;
    'sweep: for t in 0..n as u32 {
        let mut ops = 0usize;
        loop {
            if fr.faces.len() == face_count {
                break 'sweep;
            }
            if !d.bit(&mut m.more[ops.min(2)]) {
                break;
            }
            let c = ops.min(2);
            if !d.bit(&mut m.explicit[c]) {
                let above = match d.bit(&mut m.top[anchor_ctx(&fr, t, ops, last_zero)]) {
                    true => m.anchor[(ops > 0) as usize].decode(d).saturating_add(1),
                    false => 0,
                };
                last_zero = above == 0;
                let anchor = below(&fr.front, fr.front.len, above).ok_or("fan anchor beyond the front")?;
                let backward = d.bit(&mut m.backward[dir_ctx(&fr, anchor, last_back)]);
                last_back = backward as usize;
                let limit = face_count - fr.faces.len();
                for f in fan(&fr, anchor, backward, t, limit, |c| d.bit(&mut m.more_fan[c]))? {
                    fr.push(f);
                }
            } else {
                let mut f = [0, 0, t];
                for (j, v) in f.iter_mut().take(2).enumerate() {
                    *v = if d.bit(&mut m.ex_front[j]) {
                        below(&fr.front, fr.front.len, m.ex_front_d.decode(d))
                    } else if d.bit(&mut m.ex_float[j]) {
                        below(&fr.unseen, fr.unseen.rank(t as usize), m.ex_float_d.decode(d))
                    } else {
                        t.checked_sub(1).and_then(|x| x.checked_sub(m.ex_label.decode(d)))
                    }
                    .filter(|&v| v < t)
                    .ok_or("explicit triangle vertex out of range")?;
                }
                if degenerate(f) {
                    return Err("degenerate explicit triangle".into());
                }
                fr.push(f);
            }
            ops += 1;
        }
        if d.overrun() {
            return Err("truncated".into());
        }
    }
    if fr.faces.len() != face_count {
        return Err(format!("{} triangles decoded, {face_count} expected", fr.faces.len()));
    }
    Ok(fr.faces)
}
