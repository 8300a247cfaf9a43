//! `dms info`.

use anyhow::{Context, Result};
use dms_core::{container, metrics, Limits};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The .dms file.
    pub input: PathBuf,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
    /// List every chunk.
    #[arg(long)]
    pub chunks: bool,
}

pub fn run(a: Args) -> Result<()> {
    let bytes = std::fs::read(&a.input).with_context(|| format!("reading {}", a.input.display()))?;
    if let Ok(pre) = container::parse_preamble(&bytes, &Limits::default()) {
        if (bytes.len() as u64) < pre.base_len {
            anyhow::bail!(
                "{} is truncated: {} of {} bytes, and its base layer needs the first {} (a .dms {}.{} file)",
                a.input.display(),
                bytes.len(),
                pre.file_len,
                pre.base_len,
                pre.major,
                pre.minor
            );
        }
    }
    let (pre, base) = container::parse_head(&bytes, &Limits::default()).with_context(|| format!("reading {}", a.input.display()))?;
    let h = &base.header;
    let (n, f) = (h.vertices as usize, h.frames as usize);
    let frame_side: usize = base.side.iter().map(Vec::len).sum();
    // Basis columns travel in the chunks (format.md, section 3); count them as side info.
    let columns: u64 = base
        .chunks
        .iter()
        .filter_map(|c| bytes.get(c.offset as usize..(c.offset + c.len as u64) as usize).map(|d| container::column_bytes(d, c.span)))
        .sum();
    let side = frame_side + columns as usize;
    let chunk_bytes: u64 = base.chunks.iter().map(|c| c.len as u64).sum();
    let transform = match h.transform {
        container::TransformSpec::None => "none".to_string(),
        container::TransformSpec::Sgwt { scales, order, k, lambda_max, .. } => {
            format!("sgwt (J={scales}, K={k}, order {order}, lambda_max {lambda_max:.4})")
        }
        container::TransformSpec::Lifting { levels, staged: true } => format!("lifting ({levels} levels, staged prediction)"),
        container::TransformSpec::Lifting { levels, staged: false } => format!("lifting ({levels} levels)"),
    };
    let coder = h.coder.name();
    // A file shorter than its preamble says: the chunks wholly present, and their error.
    let present = bytes.len() as u64;
    let whole = base.chunks.iter().take_while(|c| c.offset + c.len as u64 <= present).count();
    let kg_present = whole.checked_sub(1).and_then(|i| base.chunks.get(i)).map(|c| c.kg_after as f64);
    let attributes = dms_core::attributes::of_base(&base).with_context(|| format!("reading the attributes of {}", a.input.display()))?;
    let kg = base.chunks.last().map_or(f64::NAN, |c| c.kg_after as f64);
    if a.json {
        let clusters: Vec<_> = base
            .clusters
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let key = base.keys.get(k).copied().flatten();
                serde_json::json!({"start": c.start, "frames": c.len, "components": c.components, "planes": c.planes, "groups": c.groups, "split": c.split, "key": key})
            })
            .collect();
        let mut v = serde_json::json!({
            "version": format!("{}.{}", pre.major, pre.minor),
            "vertices": n, "frames": f, "triangles": h.triangles,
            "bytes": pre.file_len, "base_layer_bytes": pre.base_len,
            "connectivity_bytes": base.connectivity.len(), "side_info_bytes": side, "basis_column_bytes": columns,
            "side_info_share": side as f64 / pre.file_len as f64, "chunk_bytes": chunk_bytes,
            "bpfv": metrics::bpfv(pre.file_len, n, f),
            "connectivity_bits_per_triangle": 8.0 * base.connectivity.len() as f64 / (h.triangles.max(1) as f64),
            "transform": transform, "pca": if h.joint { "joint" } else { "axis" }, "coder": coder, "quant_bits": h.quant_bits, "levels": h.levels,
            "step": h.step, "clusters": clusters, "chunk_count": base.chunks.len(), "kg_full": kg, "fps": h.fps,
            "attribute_bytes": base.attributes.len(), "attributes": attributes.as_ref().map(attributes_json),
            "present_bytes": present, "truncated": present < pre.file_len, "chunks_present": whole, "kg_present": kg_present,
        });
        if a.chunks {
            v["chunks"] = base
                .chunks
                .iter()
                .map(|c| serde_json::json!({"offset": c.offset, "length": c.len, "crc32": c.crc, "cluster": c.cluster, "group": c.group, "level": c.level, "kg_after": c.kg_after}))
                .collect();
        }
        say!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    say!("{}: .dms {}.{}", a.input.display(), pre.major, pre.minor);
    if present < pre.file_len {
        let kg = kg_present.map_or("the base layer alone".to_string(), |k| format!("KG {k:.5} %"));
        say!(
            "  TRUNCATED     {present} of {} bytes: the base layer and {whole} of {} chunks ({kg}); \
             `dms decode --bytes {present}` decodes them. The figures below are the whole file's",
            pre.file_len,
            base.chunks.len()
        );
    }
    say!("  sequence      {n} vertices x {f} frames, {} triangles, {}", h.triangles, match h.fps {
        Some(r) => format!("{r} fps ({:.3} s)", f as f64 / r),
        None => "no frame rate recorded".to_string(),
    });
    say!("  size          {} bytes = {:.4} bpfv (whole file)", pre.file_len, metrics::bpfv(pre.file_len, n, f));
    say!("  base layer    {} bytes: connectivity {} ({:.2} bits/triangle), rotations and means {frame_side}",
        pre.base_len, base.connectivity.len(), 8.0 * base.connectivity.len() as f64 / h.triangles.max(1) as f64);
    if let Some(attrs) = &attributes {
        say!("  attributes    {} bytes: {attrs}", base.attributes.len());
    }
    let what = if base.keys.iter().any(Option::is_some) { "basis columns and prediction weights" } else { "basis columns" };
    say!("  side info     {side} bytes = {:.1} % of the file ({what} {columns} bytes, in the chunks)",
        100.0 * side as f64 / pre.file_len as f64);
    say!(
        "  coefficients  {} chunks, {chunk_bytes} bytes; coder {coder}, transform {transform}, {} trajectory PCA",
        base.chunks.len(),
        if h.joint { "joint" } else { "per-axis" }
    );
    say!("  quantization  q = {}, step {:.3e} ({:.2e} of the bbox diagonal), {} levels", h.quant_bits, h.step, h.step / h.bbox_diagonal.max(f64::MIN_POSITIVE), h.levels);
    say!("  KG error      {kg:.5} % (recorded by the encoder for the whole file)");
    say!("  clusters      {}", base.clusters.len());
    for (k, c) in base.clusters.iter().enumerate() {
        let key = base.keys.get(k).copied().flatten().map_or(String::new(), |key| format!(", predicted from {key}"));
        let streams = if c.streams() > 1 { format!(", {} streams", c.streams()) } else { String::new() };
        say!("    {k:>3}: frames {:>5}..{:<5} p = {:?}, {} planes{streams}{key}", c.start, c.start + c.len, c.components, c.planes);
    }
    if a.chunks {
        say!("  chunks (offset, bytes, cluster, group, level, KG after)");
        for c in &base.chunks {
            say!("    {:>10} {:>8} {:>4} {:>2} {:>3} {:.5}", c.offset, c.len, c.cluster, c.group, c.level, c.kg_after);
        }
    }
    Ok(())
}

fn attributes_json(a: &dms_core::attributes::Attributes) -> serde_json::Value {
    use dms_core::attributes::TexCoords;
    let (uv, uv_count) = match &a.uv {
        Some(TexCoords::PerVertex(v)) => (Some("per vertex"), v.len()),
        Some(TexCoords::PerCorner { values, .. }) => (Some("per corner"), values.len()),
        None => (None, 0),
    };
    serde_json::json!({
        "uv": uv, "uv_count": uv_count,
        "materials": a.materials.as_ref().map(|l| &l.names), "groups": a.groups.as_ref().map(|l| &l.names),
        "material_libraries": a.material_libraries.iter()
            .map(|l| serde_json::json!({ "name": l.name, "text_bytes": l.text.as_ref().map(String::len) }))
            .collect::<Vec<_>>(),
    })
}
