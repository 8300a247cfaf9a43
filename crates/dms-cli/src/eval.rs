//! `dms eval`: the paper's Table 2 layout (KG error, rate, size, ratio) for several bit-plane
//! counts sm, with the non-embedded range coder at several quantization settings beside it.

use crate::encode::CodecArgs;
use crate::input;
use anyhow::{Context, Result};
use dms_core::{metrics, Coder, EncoderConfig, Limits, Sequence};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// As for `dms encode`; builtin:cylinder is the default demo.
    #[arg(default_value = "builtin:cylinder")]
    pub input: String,
    #[command(flatten)]
    pub source: input::InputArgs,
    #[command(flatten)]
    pub codec: CodecArgs,
    /// Bit-plane counts sm for the speck rows.
    #[arg(long, value_delimiter = ',', default_value = "2,4,6,8")]
    pub planes: Vec<u8>,
    /// Quantization bits for the range-coder rows ("none" for no rows).
    #[arg(long, value_delimiter = ',', default_value = "6,8,10,12")]
    pub range_bits: Vec<String>,
    /// Whole-file rates (bpfv) for budgeted speck rows (`dms encode --bpfv R`), e.g. 1.21,2.68,5.74.
    #[arg(long, value_delimiter = ',')]
    pub bpfv: Vec<f64>,
    /// KG targets (%) for speck rows of the smallest file meeting them (`dms encode --kg E`).
    #[arg(long, value_delimiter = ',')]
    pub kg: Vec<f64>,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
    /// Also draw the streaming rate-distortion curve (every chunk boundary of a full-quality
    /// file) of each transform, with the paper's Table 2 points for its sequences, to this SVG.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// No progress on stderr (the table or the JSON still print).
    #[arg(short, long)]
    pub quiet: bool,
}

/// The seed paper's Table 2 (KG % at bpfv) for a sequence it reports, recognised by N and F.
fn paper_points(n: usize, f: usize) -> Option<(&'static str, Vec<(f64, f64)>)> {
    match (n, f) {
        (2904, 204) => Some(("cow", vec![(1.2099, 0.27), (2.6757, 0.0691), (5.7364, 0.0619), (11.1178, 0.0582)])),
        (3030, 400) => Some(("chicken", vec![(0.7484, 0.4268), (1.975, 0.0989), (4.6032, 0.0516), (8.6128, 0.0233)])),
        (7061, 201) => Some(("dance", vec![(0.8687, 0.2727), (1.8586, 0.0859), (3.747, 0.0811), (5.3564, 0.0808)])),
        _ => None,
    }
}

/// (bpfv, KG) at every chunk boundary of a full-quality encode with `transform`.
fn streaming_curve(seq: &Sequence, base: &EncoderConfig, transform: dms_core::Transform) -> Result<Vec<(f64, f64)>> {
    let cfg = base.clone().with_transform(transform).with_weighting(None).with_planes(None).with_budget(None).with_coder(Coder::SpeckAdaptive);
    let bytes = dms_core::encode(seq, &cfg)?;
    let mut d = dms_core::ProgressiveDecoder::new(Limits::default());
    d.feed(0, &bytes)?;
    let info = d.info().context("no base layer")?;
    Ok(info
        .chunks
        .iter()
        .map(|c| (metrics::bpfv(c.offset + c.len as u64, seq.vertex_count(), seq.frame_count()), c.kg_after as f64))
        .collect())
}

fn plot(a: &Args, seq: &Sequence, base: &EncoderConfig) -> Result<()> {
    use dms_core::Transform;
    let Some(path) = &a.plot else { return Ok(()) };
    let mut curves = Vec::new();
    for (label, t) in [
        ("lifting (default)", Transform::Lifting { levels: 4 }),
        ("sgwt (paper's transform)", Transform::Sgwt(dms_core::SgwtConfig::default())),
        ("none (PCA coefficients)", Transform::None),
    ] {
        curves.push(crate::plot::Curve { label: label.into(), points: streaming_curve(seq, base, t)?, markers_only: false });
    }
    let name = paper_points(seq.vertex_count(), seq.frame_count());
    if let Some((seqname, pts)) = &name {
        curves.push(crate::plot::Curve { label: format!("paper, Table 2 ({seqname})"), points: pts.clone(), markers_only: true });
    }
    let title = format!("{}: {} vertices x {} frames", a.input, seq.vertex_count(), seq.frame_count());
    crate::plot::draw(path, &title, &curves)
}

struct Row {
    mode: String,
    setting: String,
    bytes: usize,
    bpfv: f64,
    /// Without the connectivity (what the paper's rates count).
    geometry_bpfv: f64,
    kg: f64,
    rmse: f64,
    max: f64,
    encode_s: f64,
    decode_s: f64,
}

fn connectivity_bytes(bytes: &[u8]) -> u64 {
    dms_core::container::parse_head(bytes, &Limits::default()).map_or(0, |(_, b)| b.connectivity.len() as u64)
}

fn run_one(seq: &Sequence, cfg: &EncoderConfig, mode: String, setting: String) -> Result<Row> {
    let t0 = Instant::now();
    let bytes = dms_core::encode(seq, cfg).with_context(|| format!("encoding {mode} {setting}"))?;
    let encode_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let dec = dms_core::decode(&bytes, &Limits::default()).with_context(|| format!("decoding {mode} {setting}"))?;
    let decode_s = t1.elapsed().as_secs_f64();
    let d = metrics::distortion(seq, dec.positions());
    Ok(Row {
        mode,
        setting,
        bytes: bytes.len(),
        bpfv: metrics::bpfv(bytes.len() as u64, seq.vertex_count(), seq.frame_count()),
        geometry_bpfv: metrics::bpfv(bytes.len() as u64 - connectivity_bytes(&bytes), seq.vertex_count(), seq.frame_count()),
        kg: d.kg,
        rmse: d.rmse_rel,
        max: d.max_rel,
        encode_s,
        decode_s,
    })
}

pub fn run(a: Args) -> Result<()> {
    let seq = input::read(&a.input, &a.source)?;
    let base = a.codec.config()?;
    let transform = a.codec.transform.clone();
    let mut rows = Vec::new();
    let speck = if base.coder.is_embedded() { base.coder } else { Coder::Speck };
    let label = format!("{}/{transform}", if speck == Coder::Speck { "speck" } else { "speck-a" });
    // Every configuration first (bad --range-bits before any work), then the encodes.
    let mut jobs: Vec<(EncoderConfig, String, String)> = Vec::new();
    for &sm in &a.planes {
        jobs.push((base.clone().with_coder(speck).with_planes(sm), label.clone(), format!("sm={sm}")));
    }
    for &r in &a.bpfv {
        jobs.push((base.clone().with_coder(speck).with_planes(None).with_budget(dms_core::Budget::Bpfv(r)), label.clone(), format!("R={r}")));
    }
    for &e in &a.kg {
        jobs.push((base.clone().with_coder(speck).with_planes(None).with_budget(dms_core::Budget::Kg(e)), label.clone(), format!("KG<={e}")));
    }
    for q in a.range_bits.iter().filter(|q| q.as_str() != "none") {
        let q: u8 = q.parse().with_context(|| format!("--range-bits {q:?}: expected numbers or none"))?;
        jobs.push((base.clone().with_coder(Coder::Range).with_quant_bits(q).with_planes(None), format!("range/{transform}"), format!("q={q}")));
    }
    let progress = crate::output::Progress::new(a.quiet);
    let bar = crate::output::Bar::new(&progress, "evaluating", jobs.len() as u64, "encodes and decodes");
    for (cfg, mode, setting) in jobs {
        rows.push(run_one(&seq, &cfg, mode, setting)?);
        bar.set(rows.len() as u64);
    }
    bar.finish();
    plot(&a, &seq, &base)?;
    if let Some(path) = &a.plot {
        progress.step(format!("wrote the plot to {}", path.display()));
    }
    let raw = seq.positions().len() * 12;
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| {
                serde_json::json!({"mode": r.mode, "setting": r.setting, "bytes": r.bytes, "bpfv": r.bpfv, "geometry_bpfv": r.geometry_bpfv,
                    "kg_percent": r.kg, "rmse_rel": r.rmse, "max_rel": r.max, "ratio": raw as f64 / r.bytes as f64,
                    "encode_s": r.encode_s, "decode_s": r.decode_s})
            })
            .collect();
        let out = serde_json::json!({"input": a.input, "vertices": seq.vertex_count(), "frames": seq.frame_count(),
            "triangles": seq.faces().len(), "raw_bytes": raw, "rows": v});
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    say!(
        "{}: {} vertices x {} frames, {} triangles, raw geometry {} KB (rate counts the whole file)",
        a.input,
        seq.vertex_count(),
        seq.frame_count(),
        seq.faces().len(),
        raw / 1024
    );
    say!(
        "{:<14} {:<9} {:>10} {:>9} {:>9} {:>10} {:>10} {:>10} {:>9} {:>9} {:>9}",
        "mode", "setting", "KG(%)", "bpfv", "geo bpfv", "size(KB)", "ratio", "RMSE/diag", "max/diag", "enc(s)", "dec(s)"
    );
    for r in &rows {
        say!(
            "{:<14} {:<9} {:>10.4} {:>9.4} {:>9.4} {:>10.1} {:>10} {:>10.2e} {:>9.2e} {:>9.3} {:>9.3}",
            r.mode,
            r.setting,
            r.kg,
            r.bpfv,
            r.geometry_bpfv,
            r.bytes as f64 / 1024.0,
            format!("1:{:.2}", raw as f64 / r.bytes as f64),
            r.rmse,
            r.max,
            r.encode_s,
            r.decode_s
        );
    }
    Ok(())
}
