//! `dms fetch`: downloads a `.dms` stream by byte range, checks every chunk, decodes it
//! progressively and writes the result.
//!
//! URL is a dms-server manifest (`/v1/sequences/ID`, JSON naming the stream URL), a stream URL
//! (`/v1/sequences/ID/stream`), or a `.dms` file on any HTTP server. The first request asks
//! for the first 64 KiB (preamble and, usually, the whole base layer); the chunks then follow
//! in steps chosen by `--order`, each step one request where the server takes multi-range
//! requests. A server that ignores Range sends the whole file once; it is then read from memory.
//!
//! Checking: the preamble and base layer carry CRC-32s, so does every chunk (the index). A
//! chunk that fails its checksum is fetched again (up to `--retries` times); a base layer that
//! fails starts the decoder afresh.
//!
//! Resume: within a run, a dropped connection, a timeout or a 5xx is retried with exponential
//! backoff, and only the bytes still missing are asked for (a chunk cut in the middle is
//! completed from where it stopped). Across runs, with `-o OUT`, every byte received is
//! appended to `OUT.partial` as it arrives; a later `dms fetch` with the same OUT replays it
//! (the decoder checks it again like any input) when the server's preamble is the same, and
//! fetches only what is missing. The file is deleted once OUT is written.

use crate::decode::write_sequence;
use crate::http::{HttpError, Opened, Part, Retry, Source};
use crate::output::{self, Progress};
use anyhow::{anyhow, bail, Context, Result};
use dms_core::container::{self, ChunkRecord, PREAMBLE_LEN};
use dms_core::sparse::RangeSet;
use dms_core::{metrics, ChunkProblem, Event, FileInfo, Limits, ProgressiveDecoder, Sequence};
use std::io::{Read, Write};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The order chunks are fetched in. Each keeps a chunk after the earlier levels of its own
/// (cluster, band group), which the decoder needs first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Order {
    /// File order, level-major: every cluster refines together (uniform quality over time).
    Plane,
    /// Cluster by cluster, all levels of cluster 0 first: playback from the start.
    Time,
    /// Lowest band group first (coarse spatial bands before fine ones); equals plane when the
    /// file has one group per cluster.
    Band,
}

#[derive(clap::Args)]
pub struct Args {
    /// dms-server manifest or stream URL, or the URL of a .dms file on any HTTP server.
    pub url: String,
    /// What to write, as `dms decode -o` (an OBJ folder, .pc2, .mdd, .glb); checked before the
    /// first request. Without it nothing is written.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Use at most this many bytes of the file (base layer included), in --order.
    #[arg(long, conflicts_with = "kg")]
    pub budget: Option<u64>,
    /// Stop at the file-order prefix whose recorded KG error (percent) is at most E.
    #[arg(long)]
    pub kg: Option<f64>,
    /// Only frames A..B (from 0; B excluded) or one frame A: the base layer and the chunks of
    /// the clusters that hold them; OUT gets those frames.
    #[arg(long, value_parser = crate::input::parse_frames, conflicts_with = "original")]
    pub frames: Option<Range<usize>>,
    /// Chunk order: plane (file order), time (cluster by cluster), band (lowest band first).
    #[arg(long, value_enum, default_value = "plane")]
    pub order: Order,
    /// Print a row per step: bytes, bpfv, planes, KG error (with --original), elapsed time.
    #[arg(long)]
    pub report: bool,
    /// The original sequence, for the KG column of --report (INPUT as for `dms encode`).
    #[arg(long)]
    pub original: Option<String>,
    /// OBJ file with the connectivity for a .pc2 --original.
    #[arg(long)]
    pub faces: Option<PathBuf>,
    /// Tries per request (and per chunk failing its checksum) before giving up.
    #[arg(long, default_value_t = 6)]
    pub retries: u32,
    /// First backoff wait in milliseconds (doubling, at most 10 s).
    #[arg(long, default_value_t = 200)]
    pub backoff_ms: u64,
    /// Network timeout in seconds (connect, response, each read).
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Size of the first, speculative request (the preamble and, if it fits, the base layer).
    #[arg(long, default_value_t = 65536)]
    pub first_bytes: u64,
    /// Ignore and overwrite OUT.partial instead of resuming from it.
    #[arg(long)]
    pub no_resume: bool,
    /// No progress messages (the --report table still prints).
    #[arg(short, long)]
    pub quiet: bool,
}

pub fn run(a: Args) -> Result<()> {
    let progress = Progress::new(a.quiet);
    let start = Instant::now();
    if let Some(out) = &a.output {
        output::SequenceOutput::of(out)?;
    }
    let original = a.original.as_deref().map(|o| crate::input::read(o, &crate::input::InputArgs::faces(a.faces.as_ref()))).transpose()?;
    let retry = Retry { attempts: a.retries.max(1), base: Duration::from_millis(a.backoff_ms), max: Duration::from_secs(10) };
    let timeout = Duration::from_secs_f64(a.timeout.max(0.1));
    let mut src = Source::new(&a.url, retry, timeout);
    if !a.quiet {
        src.on_retry = Box::new(|m| eprintln!("  retry: {m}"));
    }

    let partial = a.output.as_deref().map(partial_path);
    let resumed = match (&partial, a.no_resume) {
        (Some(p), false) if p.exists() => read_log(p),
        _ => Vec::new(),
    };

    // The first request: the preamble and, speculatively, the base layer.
    let first_len = if !resumed.is_empty() {
        PREAMBLE_LEN as u64
    } else {
        a.budget.unwrap_or(u64::MAX).min(a.first_bytes).max(PREAMBLE_LEN as u64)
    };
    let mut hops = 0;
    let first = loop {
        match src.open(0..first_len).map_err(http_error)? {
            Opened::Stream(p) => break p,
            Opened::Manifest(u) if hops < 3 => {
                progress.step(format!("manifest: stream at {u}"));
                src.url = u;
                hops += 1;
            }
            Opened::Manifest(u) => bail!("{}: manifest chain too long (last: {u})", a.url),
        }
    };
    let preamble = prefix_bytes(&first, PREAMBLE_LEN);
    let pre = container::parse_preamble(&preamble, &Limits::default())
        .with_context(|| format!("{}: not a .dms stream", src.url))?;

    let mut s = Session::new(retry.attempts, a.quiet);
    if !resumed.is_empty() {
        if prefix_bytes(&resumed, PREAMBLE_LEN) == preamble {
            let n: u64 = resumed.iter().map(|p| p.bytes.len() as u64).sum();
            progress.step(format!("resuming: {n} bytes from {}", partial.as_ref().map_or(String::new(), |p| p.display().to_string())));
            for p in &resumed {
                s.feed_clipped(p, pre.base_len, &mut src)?;
            }
        } else {
            progress.step("the partial download is of another version of the file: starting over");
        }
    }
    if let Some(p) = &partial {
        s.log = Some(Log::open(p, !resumed.is_empty() && !s.have.is_empty())?);
    }
    for p in &first {
        s.feed_clipped(p, pre.base_len, &mut src)?;
    }

    // The base layer (one more request if it did not fit in the first).
    let mut base_tries = 0;
    while s.dec.info().is_none() {
        let want = s.have.missing(std::slice::from_ref(&(0..pre.base_len)));
        if want.is_empty() {
            // Every byte is in, yet no base layer: it failed its checksum. Start over.
            base_tries += 1;
            if base_tries >= retry.attempts {
                bail!("{}: the base layer fails its checksum every time", src.url);
            }
            progress.step("base layer failed its checksum: fetching it again");
            s.reset();
            continue;
        }
        for p in src.fetch(&want).map_err(http_error)? {
            s.feed_clipped(&p, pre.base_len, &mut src)?;
        }
    }
    let info = s.dec.info().cloned().ok_or_else(|| anyhow!("no base layer"))?;
    progress.step(format!(
        "{}: {} vertices x {} frames, {} chunks, {} bytes ({} of base layer)",
        src.url,
        info.vertices,
        info.frames,
        info.chunks.len(),
        info.file_len,
        info.base_len
    ));

    if a.budget.is_some_and(|b| b < info.base_len) {
        progress.step(format!("the budget is below the base layer ({} bytes): the base layer only", info.base_len));
    }
    if let Some(f) = &a.frames {
        crate::input::check_frames(f, info.frames)?;
    }
    let plan = plan(&info, a.order, selection(&a), a.frames.clone());
    let mut report = Report::new(a.report, &info, original.as_ref(), start);
    report.row(&mut s, "base layer");
    let wanted_bytes: u64 = info.base_len + plan.iter().flat_map(|st| &st.chunks).filter_map(|&i| info.chunks.get(i)).map(|c| u64::from(c.len)).sum::<u64>();
    let bar = output::Bar::new(&progress, "fetching", wanted_bytes, "bytes");
    for step in &plan {
        let ranges = step.chunks.iter().filter_map(|&i| info.chunks.get(i)).map(chunk_range).collect::<RangeSet>().to_vec();
        loop {
            let missing = s.have.missing(&ranges);
            if missing.is_empty() {
                break;
            }
            for p in src.fetch(&missing).map_err(http_error)? {
                s.feed(&p)?;
                bar.set(s.have.len());
            }
        }
        if let Some(log) = &mut s.log {
            log.flush()?;
        }
        report.row(&mut s, &step.label);
    }

    bar.finish();
    let wanted: Vec<usize> = plan.iter().flat_map(|st| st.chunks.iter().copied()).collect();
    let missing = wanted.iter().filter(|&&i| !s.applied.get(i).copied().unwrap_or(false)).count();
    if missing > 0 {
        bail!("{missing} of {} chunks could not be applied", wanted.len());
    }
    let st = src.stats;
    progress.step(format!(
        "{} chunks, {} of {} bytes in {} requests ({} bytes on the wire{}{}{}{})",
        wanted.len(),
        s.have.len(),
        info.file_len,
        st.requests,
        st.wire_bytes,
        if st.retries > 0 { format!(", {} retries", st.retries) } else { String::new() },
        if s.refetched > 0 { format!(", {} chunks refetched after a checksum failure", s.refetched) } else { String::new() },
        if st.ignored_range { ", the server ignores Range".to_string() } else { String::new() },
        match st.multipart {
            Some(false) if !st.ignored_range => ", one range per request".to_string(),
            _ => String::new(),
        },
    ));
    if let Some(out) = &a.output {
        let fps = s.dec.info().and_then(|i| i.fps);
        match a.frames.clone() {
            Some(f) => write_sequence(out, &crate::input::window_sequence(&mut s.dec, f)?, fps)?,
            // Frames synthesized as they are written (no F x N buffer), as `dms decode` does.
            None => write_sequence(out, &dms_core::Reconstruction::new(&mut s.dec).context("no base layer")?, fps)?,
        }
        progress.step(format!("wrote {}", out.display()));
        if let Some(p) = &partial {
            drop(s.log.take());
            let _ = std::fs::remove_file(p);
        }
    }
    Ok(())
}

fn http_error(e: HttpError) -> anyhow::Error {
    anyhow!("{e}")
}

/// The decoder and what has been fed to it.
struct Session {
    dec: ProgressiveDecoder,
    /// Byte ranges fed and not rejected.
    have: RangeSet,
    applied: Vec<bool>,
    rejects: Vec<u32>,
    refetched: u64,
    max_rejects: u32,
    log: Option<Log>,
    quiet: bool,
}

impl Session {
    fn new(max_rejects: u32, quiet: bool) -> Self {
        Session {
            dec: ProgressiveDecoder::new(Limits::default()),
            have: RangeSet::default(),
            applied: Vec::new(),
            rejects: Vec::new(),
            refetched: 0,
            max_rejects,
            log: None,
            quiet,
        }
    }

    fn reset(&mut self) {
        self.dec = ProgressiveDecoder::new(Limits::default());
        self.have = RangeSet::default();
        self.applied.clear();
    }

    /// Feeds the part of `p` before `base_len`; the rest goes back to the source's cache, to be
    /// fed when a step asks for it (a budget or an order may not want it at all).
    fn feed_clipped(&mut self, p: &Part, base_len: u64, src: &mut Source) -> Result<()> {
        let cut = usize::try_from(base_len.saturating_sub(p.offset)).unwrap_or(usize::MAX).min(p.bytes.len());
        if cut > 0 {
            self.feed(&Part { offset: p.offset, bytes: p.bytes[..cut].to_vec() })?;
        }
        if cut < p.bytes.len() {
            src.stash(&Part { offset: p.offset + cut as u64, bytes: p.bytes[cut..].to_vec() });
        }
        Ok(())
    }

    fn feed(&mut self, p: &Part) -> Result<()> {
        if p.bytes.is_empty() {
            return Ok(());
        }
        if let Some(log) = &mut self.log {
            log.append(p)?;
        }
        let had_info = self.dec.info().is_some();
        let events = match self.dec.feed(p.offset, &p.bytes) {
            Ok(ev) => ev,
            Err(e) if !had_info && is_checksum(&e) => {
                // A damaged preamble or base layer: forget it; the caller fetches it again.
                if !self.quiet {
                    eprintln!("  {e}: fetching the base layer again");
                }
                self.reset();
                return Ok(());
            }
            Err(e) => return Err(e).context("decoding"),
        };
        self.have.insert(p.range());
        if let Some(info) = self.dec.info() {
            let n = info.chunks.len();
            self.applied.resize(n, false);
            self.rejects.resize(n, 0);
        }
        for ev in events {
            match ev {
                Event::BaseLayerReady => {}
                Event::ChunkApplied(id) => {
                    if let Some(a) = self.applied.get_mut(id.index) {
                        *a = true;
                    }
                }
                Event::ChunkRejected { id, reason } => {
                    let rec = self.dec.info().and_then(|i| i.chunks.get(id.index)).copied();
                    let Some(rec) = rec else { continue };
                    if reason != ChunkProblem::Checksum {
                        bail!("chunk {} (cluster {}, level {}) is unusable: {reason:?}", id.index, id.cluster, id.level);
                    }
                    self.have.remove(chunk_range(&rec));
                    let r = self.rejects.get_mut(id.index).map(|r| {
                        *r += 1;
                        *r
                    });
                    if r.unwrap_or(0) >= self.max_rejects {
                        bail!(
                            "chunk {} (bytes {}..{}) failed its checksum {} times",
                            id.index,
                            rec.offset,
                            rec.offset + rec.len as u64,
                            self.max_rejects
                        );
                    }
                    self.refetched += 1;
                    if !self.quiet {
                        eprintln!(
                            "  chunk {} (cluster {}, level {}, bytes {}..{}) failed its checksum: fetching it again",
                            id.index,
                            id.cluster,
                            id.level,
                            rec.offset,
                            rec.offset + rec.len as u64
                        );
                    }
                }
            }
        }
        Ok(())
    }
}

fn is_checksum(e: &dms_core::Error) -> bool {
    matches!(e, dms_core::Error::Format(f) if matches!(f.kind, dms_core::FormatErrorKind::Checksum { .. }))
}

fn chunk_range(c: &ChunkRecord) -> Range<u64> {
    c.offset..c.offset + c.len as u64
}

/// The first `n` bytes of the file found in `parts`, if they start at 0.
fn prefix_bytes(parts: &[Part], n: usize) -> Vec<u8> {
    parts.iter().find(|p| p.offset == 0).map(|p| p.bytes[..n.min(p.bytes.len())].to_vec()).unwrap_or_default()
}

/// Which chunks to fetch.
#[derive(Clone, Copy, Debug)]
pub enum Selection {
    All,
    Budget(u64),
    Kg(f64),
}

fn selection(a: &Args) -> Selection {
    match (a.budget, a.kg) {
        (Some(b), _) => Selection::Budget(b),
        (_, Some(e)) => Selection::Kg(e),
        _ => Selection::All,
    }
}

/// One step of a fetch: chunk indices and a label for the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub label: String,
    pub chunks: Vec<usize>,
}

/// Chunks to fetch, in `order`, grouped into steps: a level (plane), a cluster (time) or a
/// (band group, level) pair (band). A budget takes chunks in that order while they fit; `--kg`
/// takes the file-order prefix reaching the target (the index records KG in file order).
/// `frames` keeps only the chunks of the clusters that hold those frames.
pub fn plan(info: &FileInfo, order: Order, sel: Selection, frames: Option<Range<usize>>) -> Vec<Step> {
    let c = &info.chunks;
    let wanted = |i: usize| frames.as_ref().is_none_or(|f| info.needs(c[i].cluster, f));
    let mut idx: Vec<usize> = (0..c.len()).filter(|&i| c[i].len > 0 && wanted(i)).collect();
    match order {
        Order::Plane => {}
        Order::Time => idx.sort_by_key(|&i| c[i].cluster),
        // Band groups coarse to fine, each level by level (a group's streams side by side).
        Order::Band => idx.sort_by_key(|&i| (info.band_group(&c[i]), c[i].level)),
    }
    match sel {
        Selection::All => {}
        Selection::Budget(b) => {
            let mut used = info.base_len;
            let fit = idx.iter().take_while(|&&i| {
                used += c[i].len as u64;
                used <= b
            });
            idx = fit.copied().collect();
        }
        Selection::Kg(e) => {
            let mut keep = vec![false; c.len()];
            for (i, rec) in c.iter().enumerate() {
                keep[i] = true;
                if f64::from(rec.kg_after) <= e {
                    break;
                }
            }
            idx.retain(|&i| keep[i]);
        }
    }
    let key = |i: usize| -> (u32, String) {
        let r = &c[i];
        match order {
            Order::Plane => (r.level as u32, format!("level {}", r.level)),
            Order::Time => (r.cluster as u32, format!("cluster {}", r.cluster)),
            Order::Band => {
                let b = info.band_group(r);
                ((b as u32) << 8 | r.level as u32, format!("band {b} level {}", r.level))
            }
        }
    };
    let mut steps: Vec<(u32, Step)> = Vec::new();
    for i in idx {
        let (k, label) = key(i);
        match steps.last_mut() {
            Some((lk, st)) if *lk == k => st.chunks.push(i),
            _ => steps.push((k, Step { label, chunks: vec![i] })),
        }
    }
    steps.into_iter().map(|(_, s)| s).collect()
}

/// The `--report` table.
struct Report<'a> {
    on: bool,
    start: Instant,
    original: Option<&'a Sequence>,
    streams: Vec<(u16, u8)>,
    chunks: Vec<ChunkRecord>,
    n: usize,
    f: usize,
    step: usize,
}

impl<'a> Report<'a> {
    fn new(on: bool, info: &FileInfo, original: Option<&'a Sequence>, start: Instant) -> Self {
        let mut streams: Vec<(u16, u8)> = info.chunks.iter().map(|c| (c.cluster, c.group)).collect();
        streams.sort_unstable();
        streams.dedup();
        // The table is a side channel: if its reader goes away, the download goes on unreported.
        let on = on && output::line(format_args!("{:>4}  {:<20} {:>10} {:>9} {:>7} {:>10} {:>8}", "step", "fetched", "bytes", "bpfv", "planes", "KG(%)", "time(s)"));
        Report { on, start, original, streams, chunks: info.chunks.clone(), n: info.vertices, f: info.frames, step: 0 }
    }

    fn row(&mut self, s: &mut Session, label: &str) {
        if !self.on {
            return;
        }
        let bytes = s.have.len();
        // Planes of a (cluster, group) stream = the levels its applied chunks span; the column
        // gives the range over streams.
        let mut count = vec![0usize; self.streams.len()];
        for (c, &a) in self.chunks.iter().zip(&s.applied) {
            if a {
                if let Ok(k) = self.streams.binary_search(&(c.cluster, c.group)) {
                    count[k] += usize::from(c.span.max(1));
                }
            }
        }
        let (lo, hi) = (count.iter().min().copied().unwrap_or(0), count.iter().max().copied().unwrap_or(0));
        let planes = if lo == hi { lo.to_string() } else { format!("{lo}-{hi}") };
        let kg = match (self.original, s.dec.frames()) {
            (Some(o), Some(fr)) if o.positions().len() == fr.len() => format!("{:.4}", metrics::distortion(o, fr).kg),
            (Some(_), Some(_)) => "size?".to_string(),
            _ => "-".to_string(),
        };
        self.on = output::line(format_args!(
            "{:>4}  {:<20} {:>10} {:>9.4} {:>7} {:>10} {:>8.3}",
            self.step,
            label,
            bytes,
            metrics::bpfv(bytes, self.n, self.f),
            planes,
            kg,
            self.start.elapsed().as_secs_f64()
        ));
        self.step += 1;
    }
}

/// `OUT.partial` beside OUT (`frames/` gives `frames.partial`).
fn partial_path(out: &Path) -> PathBuf {
    let name = out.file_name().map_or_else(|| "out".into(), |n| n.to_string_lossy().into_owned());
    out.with_file_name(format!("{name}.partial"))
}

/// The resume log: a magic line, then records `u64 offset, u32 length, bytes` (little-endian) of
/// everything received, in arrival order. A record cut by a crash is ignored on reading.
struct Log {
    w: std::io::BufWriter<std::fs::File>,
}

const LOG_MAGIC: &[u8; 8] = b"DMSPART1";

impl Log {
    fn open(path: &Path, append: bool) -> Result<Self> {
        let ctx = || format!("writing {}", path.display());
        let f = if append {
            std::fs::OpenOptions::new().append(true).open(path).with_context(ctx)?
        } else {
            let mut f = std::fs::File::create(path).with_context(ctx)?;
            f.write_all(LOG_MAGIC).with_context(ctx)?;
            f
        };
        Ok(Log { w: std::io::BufWriter::new(f) })
    }

    fn append(&mut self, p: &Part) -> Result<()> {
        let len = u32::try_from(p.bytes.len()).context("part over 4 GiB")?;
        self.w.write_all(&p.offset.to_le_bytes())?;
        self.w.write_all(&len.to_le_bytes())?;
        self.w.write_all(&p.bytes)?;
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.w.flush().context("writing the partial download")
    }
}

impl Drop for Log {
    fn drop(&mut self) {
        let _ = self.w.flush();
    }
}

/// The records of a resume log (none if it is not one).
fn read_log(path: &Path) -> Vec<Part> {
    let mut bytes = Vec::new();
    if std::fs::File::open(path).and_then(|mut f| f.read_to_end(&mut bytes)).is_err() || !bytes.starts_with(LOG_MAGIC) {
        return Vec::new();
    }
    let mut out = Vec::new();
    let mut at = LOG_MAGIC.len();
    while let Some(head) = bytes.get(at..at + 12) {
        let offset = u64::from_le_bytes(head[..8].try_into().unwrap_or_default());
        let len = u32::from_le_bytes(head[8..].try_into().unwrap_or_default()) as usize;
        let Some(data) = bytes.get(at + 12..at + 12 + len) else { break };
        out.push(Part { offset, bytes: data.to_vec() });
        at += 12 + len;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> FileInfo {
        let enc = dms_core::encode(&dms_core::synth::twisting_cylinder(24, 20, 40), &dms_core::EncoderConfig::default()).unwrap();
        let mut d = ProgressiveDecoder::new(Limits::default());
        d.feed(0, &enc).unwrap();
        d.info().unwrap().clone()
    }

    #[test]
    fn orders_keep_levels_in_order_within_each_stream() {
        let info = info();
        for order in [Order::Plane, Order::Time, Order::Band] {
            let plan = plan(&info, order, Selection::All, None);
            let all: Vec<usize> = plan.iter().flat_map(|s| s.chunks.clone()).collect();
            assert_eq!(all.len(), info.chunks.len(), "{order:?}");
            let mut last: std::collections::HashMap<(u16, u8), u8> = Default::default();
            for i in all {
                let c = &info.chunks[i];
                if let Some(&l) = last.get(&(c.cluster, c.group)) {
                    assert!(c.level > l, "{order:?}: chunk {i} after level {l}");
                }
                last.insert((c.cluster, c.group), c.level);
            }
        }
        let plane = plan(&info, Order::Plane, Selection::All, None);
        assert!(plane.windows(2).all(|w| w[0].chunks.last() < w[1].chunks.first()), "plane = file order");
    }

    #[test]
    fn budget_in_plane_order_is_the_file_prefix() {
        let info = info();
        let b = info.base_len + (info.file_len - info.base_len) / 3;
        let got: Vec<usize> = plan(&info, Order::Plane, Selection::Budget(b), None).iter().flat_map(|s| s.chunks.clone()).collect();
        let want: Vec<usize> = (0..info.chunks.len()).filter(|&i| info.chunks[i].offset + info.chunks[i].len as u64 <= b).collect();
        assert_eq!(got, want);
        assert!(!want.is_empty() && want.len() < info.chunks.len());
    }
}
