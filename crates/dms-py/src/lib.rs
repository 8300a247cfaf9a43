//! `dms._dms`: dms-core for Python (PyO3, abi3). The `dms` package (python/dms/__init__.py)
//! re-exports it; its docstrings are the user documentation, its tests are tests/test_dms.py.
//!
//! Arrays cross as numpy arrays: positions (F, N, 3) float32, faces (T, 3) uint32, both copied
//! once at the boundary. Every dms error is raised as `dms.DmsError` (a `ValueError`) with the
//! message the CLI prints. Long calls release the GIL.

use dms_core::{Budget, EncoderConfig, Event, Limits, Sequence, Want};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::Path;

create_exception!(_dms, DmsError, PyValueError, "A dms error: bad input, bad settings or a corrupt file.");

fn err(e: impl std::fmt::Display) -> PyErr {
    DmsError::new_err(e.to_string())
}

/// positions (F, N, 3) float32 and faces (T, 3) uint32 as a checked sequence.
fn sequence(positions: &PyReadonlyArray3<'_, f32>, faces: &PyReadonlyArray2<'_, u32>) -> PyResult<Sequence> {
    let p = positions.as_array();
    let (f, n, three) = p.dim();
    if three != 3 {
        return Err(err(format!("positions: shape ({f}, {n}, {three}), expected (frames, vertices, 3)")));
    }
    let t = faces.as_array();
    if t.ncols() != 3 {
        return Err(err(format!("faces: shape ({}, {}), expected (triangles, 3)", t.nrows(), t.ncols())));
    }
    let pos: Vec<[f32; 3]> = p.outer_iter().flat_map(|fr| fr.outer_iter().map(|v| [v[0], v[1], v[2]]).collect::<Vec<_>>()).collect();
    let tri: Vec<[u32; 3]> = t.outer_iter().map(|r| [r[0], r[1], r[2]]).collect();
    Sequence::new(n, tri, pos).map_err(err)
}

/// A sequence as the (positions, faces) pair of numpy arrays.
fn arrays<'py>(py: Python<'py>, seq: &Sequence) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let (f, n) = (seq.frame_count(), seq.vertex_count());
    Ok((positions_array(py, seq.positions(), &[f, n, 3])?, faces_array(py, seq.faces())?))
}

fn positions_array<'py>(py: Python<'py>, pos: &[[f32; 3]], shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<f32> = pos.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat).reshape(shape)?.into_any())
}

fn faces_array<'py>(py: Python<'py>, faces: &[[u32; 3]]) -> PyResult<Bound<'py, PyAny>> {
    let flat: Vec<u32> = faces.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat).reshape([faces.len(), 3])?.into_any())
}

/// Encoder settings from keyword arguments (at most one budget).
#[allow(clippy::too_many_arguments)]
fn config(bpfv: Option<f64>, kg: Option<f64>, max_bytes: Option<u64>, max_cluster_len: Option<usize>, quant_bits: Option<u8>) -> PyResult<EncoderConfig> {
    let budgets = [bpfv.is_some(), kg.is_some(), max_bytes.is_some()].iter().filter(|&&b| b).count();
    if budgets > 1 {
        return Err(err("give at most one of bpfv, kg and max_bytes"));
    }
    let mut cfg = EncoderConfig::default().with_budget(bpfv.map(Budget::Bpfv).or(kg.map(Budget::Kg)).or(max_bytes.map(Budget::Bytes)));
    if let Some(l) = max_cluster_len {
        cfg.max_cluster_len = l;
    }
    if let Some(q) = quant_bits {
        cfg.quant_bits = q;
    }
    cfg.validate().map_err(err)?;
    Ok(cfg)
}

/// Encodes a sequence into a .dms file (bytes). At most one budget: `bpfv` (bits per frame
/// and vertex, whole file), `kg` (the smallest prefix whose KG error, in percent, is at most
/// this) or `max_bytes`. Without one the file holds full quality, and every prefix decodes.
#[pyfunction]
#[pyo3(signature = (positions, faces, *, bpfv=None, kg=None, max_bytes=None, max_cluster_len=None, quant_bits=None))]
#[allow(clippy::too_many_arguments)]
fn encode<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray3<'py, f32>,
    faces: PyReadonlyArray2<'py, u32>,
    bpfv: Option<f64>,
    kg: Option<f64>,
    max_bytes: Option<u64>,
    max_cluster_len: Option<usize>,
    quant_bits: Option<u8>,
) -> PyResult<Bound<'py, PyBytes>> {
    let cfg = config(bpfv, kg, max_bytes, max_cluster_len, quant_bits)?;
    let seq = sequence(&positions, &faces)?;
    let bytes = py.detach(|| dms_core::encode(&seq, &cfg)).map_err(err)?;
    Ok(PyBytes::new(py, &bytes))
}

/// Decodes a whole .dms file to (positions, faces); with `prefix=True`, any first bytes of
/// one (as an interrupted download leaves them).
#[pyfunction]
#[pyo3(signature = (data, *, prefix=false))]
fn decode<'py>(py: Python<'py>, data: &[u8], prefix: bool) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let limits = Limits::default();
    let seq = py.detach(|| if prefix { dms_core::decode_prefix(data, &limits) } else { dms_core::decode(data, &limits) }).map_err(err)?;
    arrays(py, &seq)
}

/// Reads what the dms CLI reads to (positions, faces): a folder or list file of OBJ frames, a
/// glob, or a .pc2 point cache (its triangles from the OBJ file `faces`).
#[pyfunction]
#[pyo3(signature = (path, faces=None))]
fn read<'py>(py: Python<'py>, path: &str, faces: Option<&str>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let seq = py.detach(|| dms_core::io::read_input(path, faces.map(Path::new))).map_err(err)?;
    arrays(py, &seq)
}

/// Writes a .pc2 point cache (by extension) or else a folder of OBJ frames, atomically.
#[pyfunction]
fn write(py: Python<'_>, path: &str, positions: PyReadonlyArray3<'_, f32>, faces: PyReadonlyArray2<'_, u32>) -> PyResult<()> {
    let seq = sequence(&positions, &faces)?;
    let p = Path::new(path);
    let pc2 = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("pc2"));
    py.detach(|| if pc2 { dms_core::io::write_pc2(p, &seq) } else { dms_core::io::write_obj_sequence(p, &seq) })
        .map_err(|e| err(format!("{path}: {e}")))
}

/// The progressive decoder: feed it byte ranges in any order, ask what it wants next.
#[pyclass(module = "dms")]
struct ProgressiveDecoder {
    dec: dms_core::ProgressiveDecoder,
}

#[pymethods]
impl ProgressiveDecoder {
    #[new]
    fn new() -> Self {
        ProgressiveDecoder { dec: dms_core::ProgressiveDecoder::new(Limits::default()) }
    }

    /// Feeds `data` found at file offset `offset`; returns the events as tuples:
    /// ("base",), ("chunk", index), ("rejected", index, reason).
    fn feed<'py>(&mut self, py: Python<'py>, offset: u64, data: &[u8]) -> PyResult<Vec<Bound<'py, PyAny>>> {
        let dec = &mut self.dec;
        let events = py.detach(|| dec.feed(offset, data)).map_err(err)?;
        events
            .into_iter()
            .map(|e| -> PyResult<Bound<'py, PyAny>> {
                Ok(match e {
                    Event::BaseLayerReady => ("base",).into_pyobject(py)?.into_any(),
                    Event::ChunkApplied(id) => ("chunk", id.index).into_pyobject(py)?.into_any(),
                    Event::ChunkRejected { id, reason } => ("rejected", id.index, format!("{reason:?}")).into_pyobject(py)?.into_any(),
                })
            })
            .collect()
    }

    /// The next byte range to fetch, (start, end), or None when nothing is missing.
    fn next_wanted(&self) -> Option<(u64, u64)> {
        self.dec.next_wanted().map(|r| (r.start, r.end))
    }

    /// The missing byte ranges for one goal: all=True, max_bytes=B, kg=E, levels=L or
    /// frames=(A, B).
    #[pyo3(signature = (*, max_bytes=None, kg=None, levels=None, frames=None))]
    fn wanted(&self, max_bytes: Option<u64>, kg: Option<f64>, levels: Option<u8>, frames: Option<(usize, usize)>) -> PyResult<Vec<(u64, u64)>> {
        let goals = [max_bytes.is_some(), kg.is_some(), levels.is_some(), frames.is_some()].iter().filter(|&&b| b).count();
        if goals > 1 {
            return Err(err("give at most one of max_bytes, kg, levels and frames"));
        }
        let want = match (max_bytes, kg, levels, frames) {
            (Some(b), ..) => Want::Bytes(b),
            (_, Some(e), ..) => Want::Kg(e),
            (_, _, Some(l), _) => Want::Levels(l),
            (.., Some((start, end))) => Want::Frames { start, end },
            _ => Want::All,
        };
        Ok(self.dec.wanted(want).into_iter().map(|r| (r.start, r.end)).collect())
    }

    /// The file's figures once the base layer is in (else None).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(i) = self.dec.info() else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("vertices", i.vertices)?;
        d.set_item("frames", i.frames)?;
        d.set_item("triangles", i.triangles)?;
        d.set_item("clusters", i.clusters)?;
        d.set_item("cluster_frames", i.cluster_frames.iter().map(|r| (r.start, r.end)).collect::<Vec<_>>())?;
        // Per cluster, the key cluster it is predicted from (format 2.4), or None.
        d.set_item("keys", i.keys.clone())?;
        d.set_item("levels", i.levels)?;
        d.set_item("base_len", i.base_len)?;
        d.set_item("file_len", i.file_len)?;
        d.set_item("chunks", i.chunks.len())?;
        d.set_item("coder", i.coder.name())?;
        d.set_item("transform", i.transform.name())?;
        Ok(Some(d))
    }

    /// Chunks applied so far and their bytes.
    fn applied(&self) -> (usize, u64) {
        self.dec.applied()
    }

    /// The current reconstruction, (F, N, 3) float32 (a copy), or None before the base layer.
    fn frames<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some((f, n)) = self.dec.info().map(|i| (i.frames, i.vertices)) else { return Ok(None) };
        let Some(pos) = self.dec.frames() else { return Ok(None) };
        Ok(Some(positions_array(py, pos, &[f, n, 3])?))
    }

    /// Frame `t` alone, (N, 3) float32: one frame's synthesis (what a player draws).
    fn frame<'py>(&mut self, py: Python<'py>, t: usize) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(n) = self.dec.info().map(|i| i.vertices) else { return Ok(None) };
        let mut out = vec![[0.0f32; 3]; n];
        match self.dec.frame(t, &mut out) {
            Some(r) => r.map_err(err)?,
            None => return Ok(None),
        }
        Ok(Some(positions_array(py, &out, &[n, 3])?))
    }

    /// The triangles, (T, 3) uint32, or None before the base layer.
    fn faces<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.dec.faces().map(|f| faces_array(py, f)).transpose()
    }
}

#[pymodule]
fn _dms(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(encode, m)?)?;
    m.add_function(wrap_pyfunction!(decode, m)?)?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(write, m)?)?;
    m.add_class::<ProgressiveDecoder>()?;
    m.add("DmsError", m.py().get_type::<DmsError>())?;
    Ok(())
}
