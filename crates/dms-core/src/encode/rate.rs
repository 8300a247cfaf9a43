//! Rate control: the one owner of a file's budget (bytes, bits per frame and vertex, or a KG
//! error). It decides which chunks a candidate keeps and where its last chunk is cut, records
//! the KG error after every chunk in the index, compares candidates, and searches the design
//! (level count, components per cluster) that does best under the budget.

use super::chunks::{Chunk, Store};
use super::{candidate, replay, Built, Context, Encoded};
use crate::config::{Budget, Components};
use crate::container::{self, join_units, split_units, BaseLayer};
use crate::error::{ConfigError, Error};
use crate::metrics::bpfv;

/// An encoded file: its length, the KG error its index records for the whole file, and what
/// it is made of (a candidate that is only compared, [`Index::Last`], keeps nothing).
pub(super) struct Candidate {
    pub len: u64,
    pub kg: f64,
    file: Option<(BaseLayer, Vec<Chunk>)>,
}

impl Candidate {
    /// A design whose base layer alone exceeds the budget.
    fn infeasible() -> Candidate {
        Candidate { len: 0, kg: f64::INFINITY, file: None }
    }

    fn feasible(&self) -> bool {
        self.len > 0
    }

    /// Whether it holds its chunks (a file to write), not only its figures.
    pub fn keeps_chunks(&self) -> bool {
        self.file.is_some()
    }

    /// Writes the file: the base layer with every chunk's length and checksum, then the chunks
    /// (read from the store twice, once for the checksums).
    pub fn write(self, store: &Store, out: &mut dyn std::io::Write) -> Result<Encoded, Error> {
        let (base, chunks) = self.file.expect("only a candidate with its file is written");
        let sizes = chunks.iter().map(|c| Ok((c.len() as u32, container::crc32(&store.bytes(c)?)))).collect::<Result<Vec<_>, Error>>()?;
        out.write_all(&container::write_base(&base, &sizes)).map_err(Error::Output)?;
        for c in &chunks {
            out.write_all(&store.bytes(c)?).map_err(Error::Output)?;
        }
        out.flush().map_err(Error::Output)?;
        Ok(Encoded { bytes: self.len, kg: self.kg, levels: base.header.levels })
    }
}

/// How much of the index to fill with measured KG errors.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Index {
    /// Every chunk (the file that is returned).
    Full,
    /// Only the last chunk (a candidate in a search: only its final quality matters).
    Last,
}

/// A budget for one sequence.
pub(super) struct RateControl {
    budget: Option<Budget>,
    /// N x F.
    positions: u64,
    n: usize,
    f: usize,
}

impl RateControl {
    pub fn new(budget: Option<Budget>, n: usize, f: usize) -> RateControl {
        RateControl { budget, positions: (n as u64) * (f as u64), n, f }
    }

    /// The budget in bytes, for byte and rate budgets.
    fn bytes(&self) -> Option<u64> {
        match self.budget {
            Some(Budget::Bytes(b)) => Some(b),
            Some(Budget::Bpfv(r)) => Some((r * self.positions as f64 / 8.0).floor() as u64),
            _ => None,
        }
    }

    /// Whether the budget needs every chunk's KG error measured, whatever the index records.
    pub fn needs_each_error(&self) -> bool {
        matches!(self.budget, Some(Budget::Kg(_)))
    }

    /// Whether `best` leaves the budget unused: a file more than 3 % below a size budget, or
    /// above its KG target. Then a finer step is worth trying.
    pub fn leaves_room(&self, best: &Candidate) -> bool {
        match self.budget {
            Some(Budget::Bytes(b)) => (best.len as f64) < 0.97 * b as f64,
            Some(Budget::Bpfv(r)) => bpfv(best.len, self.n, self.f) < 0.97 * r,
            Some(Budget::Kg(t)) => best.kg > t,
            None => false,
        }
    }

    /// With a size budget the better file has the lower error; with an error target, the
    /// smaller file among those that meet it; otherwise the smaller file.
    pub fn better(&self, a: &Candidate, b: &Candidate) -> bool {
        match self.budget {
            Some(Budget::Bytes(_) | Budget::Bpfv(_)) => a.kg < b.kg,
            Some(Budget::Kg(t)) => match (a.kg <= t, b.kg <= t) {
                (true, true) => a.len < b.len,
                (x, y) if x != y => x,
                _ => a.kg < b.kg,
            },
            None => a.len < b.len,
        }
    }

    /// Keeps what the budget allows of `built`, records KG errors in its index (`index`), and
    /// writes the container.
    pub fn finish(&self, ctx: &Context, mut built: Built, index: Index) -> Result<Candidate, Error> {
        if let Some(planes) = built.planes {
            let keep: Vec<bool> = built.base.chunks.iter().map(|c| c.level < planes).collect();
            built.retain(&keep);
        }
        // Full: every chunk's KG is recorded here and stays valid for the chunks a budget keeps
        // whole; `cut` marks a last chunk cut short, `known` the whole file's KG once measured.
        let kg0 = if index == Index::Full { make_monotone(ctx, &mut built)? } else { f64::NAN };
        let (mut cut, mut known) = (false, None);
        if let Some(b) = self.bytes() {
            cut = cut_to_bytes(&ctx.store, &mut built, b)?;
        } else if let Some(Budget::Kg(target)) = self.budget {
            (cut, known) = cut_to_kg(ctx, &mut built, target)?;
        }
        let n = built.chunks.len();
        // The error of the whole file, unless the budget's search measured it.
        let whole = |built: &Built| match known {
            Some(kg) => Ok(kg),
            None => whole_kg(ctx, built, cut),
        };
        match index {
            Index::Full if n >= 1 => {
                if cut {
                    built.base.chunks[n - 1].kg_after = whole(&built)? as f32;
                }
                // A chunk cut by the budget may raise the error: then it goes.
                let before = if n >= 2 { built.base.chunks[n - 2].kg_after } else { kg0 as f32 };
                if built.base.chunks[n - 1].kg_after > before {
                    built.chunks.pop();
                    built.base.chunks.pop();
                }
            }
            Index::Full => {}
            Index::Last => {
                let kg = whole(&built)?;
                if let Some(last) = built.base.chunks.last_mut() {
                    last.kg_after = kg as f32;
                }
            }
        }
        // The KG the index records for the whole file (NaN without chunks).
        let kg = built.base.chunks.last().map_or(f64::NAN, |c| c.kg_after as f64);
        let sizes: Vec<(u32, u32)> = built.chunks.iter().map(|c| (c.len() as u32, 0)).collect();
        let len = container::write_base(&built.base, &sizes).len() as u64 + built.chunks.iter().map(|c| c.len() as u64).sum::<u64>();
        let file = (index == Index::Full).then_some((built.base, built.chunks));
        Ok(Candidate { len, kg, file })
    }
}

/// Keeps the chunks that fit `budget` bytes in file order, and a prefix of the next one (CSPECK
/// is embedded) if it holds more than the chunk's basis columns. Returns whether a chunk was cut.
fn cut_to_bytes(store: &Store, built: &mut Built, budget: u64) -> Result<bool, Error> {
    // The head's size with an empty index (each kept chunk adds a record); `write_base`
    // expects one size per record, so the records are set aside meanwhile.
    let records = std::mem::take(&mut built.base.chunks);
    let base_len = container::write_base(&built.base, &[]).len() as u64;
    built.base.chunks = records;
    let record = container::CHUNK_RECORD_LEN as u64;
    if base_len > budget {
        return Err(ConfigError(format!("budget of {budget} bytes is below the base layer ({base_len} bytes)")).into());
    }
    let mut total = base_len;
    let mut keep = 0usize;
    let mut cut_len = None;
    for c in &built.chunks {
        let need = record + c.len() as u64;
        if total + need <= budget {
            total += need;
            keep += 1;
        } else {
            let room = budget.saturating_sub(total + record) as usize;
            if room > container::plane_start(&store.bytes(c)?, built.base.chunks[keep].span) {
                cut_len = Some(room);
            }
            break;
        }
    }
    if let Some(len) = cut_len {
        built.chunks[keep].truncate(len);
        built.base.chunks[keep].len = len as u32;
        keep += 1;
    }
    let mask: Vec<bool> = (0..built.chunks.len()).map(|i| i < keep).collect();
    built.retain(&mask);
    Ok(cut_len.is_some())
}

/// Keeps the shortest prefix whose KG error meets `target`, its last chunk cut to the shortest
/// prefix that still meets it (to 1/256 of the chunk), as a byte budget would cut it. Returns
/// whether a chunk was cut and the KG error of what is kept.
fn cut_to_kg(ctx: &Context, built: &mut Built, target: f64) -> Result<(bool, Option<f64>), Error> {
    let dev2 = ctx.scan.dev2;
    let (kg0, kgs) = built.kg_each(dev2);
    let mut lo = 0;
    let mut kg = kg0;
    while kg > target && lo < built.chunks.len() {
        kg = kgs[lo];
        lo += 1;
    }
    let mask: Vec<bool> = (0..built.chunks.len()).map(|i| i < lo).collect();
    built.retain(&mask);
    let mut known = Some(kg);
    if lo == 0 || kg > target {
        return Ok((false, known));
    }
    let last = lo - 1;
    let k = built.base.chunks[last].cluster as usize;
    // Every cluster's error before the last chunk; the last one's cluster varies with the cut.
    let mut cur = built.err0.clone();
    for (rec, &e) in built.base.chunks[..last].iter().zip(&built.err_after) {
        cur[rec.cluster as usize] = e;
    }
    let rec = built.base.chunks[last];
    let full = built.chunks[last].len();
    let data = ctx.store.bytes(&built.chunks[last])?.into_owned();
    let long = built.replay(ctx, k, last, |r| {
        let before = r.snapshot();
        let (mut short, mut long) = (container::plane_start(&data, rec.span), full);
        let tolerance = (full / 256).max(16);
        while long - short > tolerance {
            let mid = (short + long) / 2;
            r.restore(&before);
            r.apply(&rec, &data[..mid])?;
            cur[k] = r.error();
            let kg = replay::kg(&cur, dev2);
            if kg <= target {
                (long, known) = (mid, Some(kg));
            } else {
                short = mid;
            }
        }
        Ok(long)
    })?;
    if long < full {
        built.chunks[last].truncate(long);
        built.base.chunks[last].len = long as u32;
        return Ok((true, known));
    }
    Ok((false, known))
}

/// The KG error of everything `built` keeps: measured errors where they hold, a replay for the
/// clusters not measured and for the cluster of a last chunk that was `cut`.
fn whole_kg(ctx: &Context, built: &Built, cut: bool) -> Result<f64, Error> {
    let clusters = built.base.clusters.len();
    let cut_cluster = if cut { built.base.chunks.last().map(|c| c.cluster as usize) } else { None };
    let errors = super::par_map(ctx.threads, clusters, |k| -> Result<f64, Error> {
        let ids = built.chunks_of(k);
        let measured = match ids.last() {
            Some(&i) => built.err_after[i],
            None => built.err0[k],
        };
        if !measured.is_nan() && cut_cluster != Some(k) {
            return Ok(measured);
        }
        built.replay(ctx, k, built.chunks.len(), |r| Ok(r.error()))
    })?;
    Ok(replay::kg(&errors, ctx.scan.dev2))
}

/// Makes the KG error non-increasing along the file order. CSPECK lowers the error of the
/// weighted coefficients at every plane, but the transforms are not orthogonal: rarely (seen
/// at the first planes of short clusters) a plane raises the signal error. Such a chunk is
/// merged with the next chunk of its stream, so no boundary shows the rise; a last chunk that
/// raises the error is dropped (it only makes things worse). Returns the KG error of the base
/// layer alone.
fn make_monotone(ctx: &Context, built: &mut Built) -> Result<f64, Error> {
    // Every pass removes a chunk, and a file without chunks passes.
    loop {
        let (kg0, kgs) = built.kg_each(ctx.scan.dev2);
        for (rec, kg) in built.base.chunks.iter_mut().zip(kgs) {
            rec.kg_after = kg as f32;
        }
        let mut prev = kg0 as f32;
        let bad = built.base.chunks.iter().position(|c| {
            let rise = c.kg_after > prev;
            prev = c.kg_after;
            rise
        });
        let Some(i) = bad else { return Ok(kg0) };
        let rec = built.base.chunks[i];
        let next = (i + 1..built.chunks.len())
            .find(|&j| built.base.chunks[j].cluster == rec.cluster && built.base.chunks[j].group == rec.group);
        // A merged plane arrives later, so the cluster's other streams' chunks in between see
        // another state (and, for a dropped one, every later chunk of the cluster does).
        let end = next.unwrap_or(built.chunks.len());
        let affected = (i + 1..end).any(|t| built.base.chunks[t].cluster == rec.cluster);
        if let Some(j) = next {
            let rj = built.base.chunks[j];
            let (a, b) = (ctx.store.bytes(&built.chunks[i])?, ctx.store.bytes(&built.chunks[j])?);
            let mut planes: Vec<Vec<u8>> = split_units(&a, rec.span).into_iter().map(<[u8]>::to_vec).collect();
            planes.extend(split_units(&b, rj.span).into_iter().map(<[u8]>::to_vec));
            drop((a, b));
            built.chunks[j] = ctx.store.keep(join_units(&planes))?;
            built.base.chunks[j].level = rec.level;
            built.base.chunks[j].span = rec.span + rj.span;
            built.base.chunks[j].len = built.chunks[j].len() as u32;
        }
        let mask: Vec<bool> = (0..built.chunks.len()).map(|t| t != i).collect();
        built.retain(&mask);
        if affected {
            built.remeasure(ctx, rec.cluster as usize)?;
        }
    }
}

/// Under a budget, how many bit-plane levels to design the stream for: more levels make the
/// side info and the kept components finer (and larger), fewer leave rate unused. Measured,
/// not guessed: a descending scan from q + 2 in steps of two while the result improves, then
/// the neighbours of the best, then every level above q + 2 the stream has
/// ([`super::analysis::Analyses::levels`]: deep transforms) and the neighbours of the best
/// again (scanning from the top instead takes another path through a bumpy curve: cow at 2.68
/// bpfv 0.1496 % against 0.1452 %).
pub(super) fn search_levels(ctx: &Context, k: usize) -> Result<Candidate, Error> {
    let start = ctx.quant_bits + 2;
    let top = start.max(super::analysis::analyse(ctx, k)?.levels(ctx) as u8);
    let mut tried: Vec<(u8, Candidate)> = Vec::new();
    let eval = |l: u8, tried: &mut Vec<(u8, Candidate)>| -> Result<(), Error> {
        if l >= 1 && l <= top && !tried.iter().any(|t| t.0 == l) {
            match candidate(ctx, k, Some(l), &[], Index::Last) {
                Ok(c) => tried.push((l, c)),
                // A design whose base layer alone exceeds the budget is not a candidate.
                Err(Error::Config(_)) => tried.push((l, Candidate::infeasible())),
                Err(e) => return Err(e),
            }
        }
        Ok(())
    };
    let best_level = |tried: &Vec<(u8, Candidate)>| {
        let mut b = 0;
        for i in 1..tried.len() {
            if ctx.rate.better(&tried[i].1, &tried[b].1) {
                b = i;
            }
        }
        tried[b].0
    };
    let mut l = start;
    let mut worse = 0;
    while l >= 2 && worse < 2 {
        eval(l, &mut tried)?;
        let feasible = tried.iter().any(|t| t.1.feasible());
        worse = if !feasible || best_level(&tried) == l { 0 } else { worse + 1 };
        l -= 2;
    }
    let neighbours = |tried: &mut Vec<(u8, Candidate)>| -> Result<(), Error> {
        let b = best_level(tried);
        eval(b + 1, tried)?;
        eval(b.saturating_sub(1), tried)
    };
    neighbours(&mut tried)?;
    for l in start + 1..=top {
        eval(l, &mut tried)?;
    }
    neighbours(&mut tried)?;
    let b = best_level(&tried);
    let feasible = tried.iter().any(|t| t.0 == b && t.1.feasible());
    // The winner again, with every chunk's KG in its index (or, if nothing fits, the error).
    let level = if feasible { b } else { 1 };
    let factors = if feasible && ctx.cfg.components == Components::Auto {
        let best = tried.into_iter().find(|t| t.0 == b).map(|t| t.1);
        search_components(ctx, k, level, best)?
    } else {
        Vec::new()
    };
    candidate(ctx, k, Some(level), &factors, Index::Full)
}

/// Up to this many clusters, [`search_components`] tries each cluster's threshold on its own
/// (2 candidates per cluster, each a whole file: O(K^2) work); above it, all clusters' at once.
const COMPONENTS_PER_CLUSTER: usize = 8;

/// p per cluster by measured result: at the chosen level, each cluster in turn tries keeping
/// components down to half and to twice the default threshold, keeping what improves the
/// file; with more than [`COMPONENTS_PER_CLUSTER`] clusters, every cluster together. Returns
/// the threshold factors (relative to the default) per cluster.
fn search_components(ctx: &Context, k: usize, level: u8, mut best: Option<Candidate>) -> Result<Vec<f64>, Error> {
    let clusters = ctx.ranges(k).len();
    let mut factors = vec![1.0; clusters];
    let each = clusters <= COMPONENTS_PER_CLUSTER;
    for i in 0..if each { clusters } else { 1 } {
        for f in [0.5, 2.0] {
            let mut trial = factors.clone();
            if each {
                trial[i] = f;
            } else {
                trial.fill(f);
            }
            let c = match candidate(ctx, k, Some(level), &trial, Index::Last) {
                Ok(c) => c,
                Err(Error::Config(_)) => continue,
                Err(e) => return Err(e),
            };
            if best.as_ref().is_none_or(|b| ctx.rate.better(&c, b)) {
                best = Some(c);
                factors = trial;
            }
        }
    }
    Ok(factors)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(len: u64, kg: f64) -> Candidate {
        Candidate { len, kg, file: None }
    }

    #[test]
    fn candidates_compare_by_the_budget() {
        let size = RateControl::new(Some(Budget::Bytes(100)), 10, 10);
        assert!(size.better(&c(100, 0.1), &c(50, 0.2)));
        let kg = RateControl::new(Some(Budget::Kg(0.3)), 10, 10);
        assert!(kg.better(&c(50, 0.29), &c(60, 0.1)));
        assert!(kg.better(&c(90, 0.3), &c(40, 0.31)));
        assert!(kg.better(&c(90, 0.4), &c(40, 0.5)));
        let none = RateControl::new(None, 10, 10);
        assert!(none.better(&c(10, 9.0), &c(11, 0.0)));
    }

    #[test]
    fn room_is_left_below_97_percent_or_above_the_target() {
        let bpfv = RateControl::new(Some(Budget::Bpfv(1.0)), 100, 80); // 1000 bytes
        assert_eq!(bpfv.bytes(), Some(1000));
        assert!(bpfv.leaves_room(&c(969, 0.0)));
        assert!(!bpfv.leaves_room(&c(971, 0.0)));
        let kg = RateControl::new(Some(Budget::Kg(0.3)), 10, 10);
        assert!(kg.leaves_room(&c(1, 0.31)) && !kg.leaves_room(&c(1, 0.3)));
        assert!(!RateControl::new(None, 1, 1).leaves_room(&c(0, 1.0)));
    }
}
