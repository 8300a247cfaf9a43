//! Which clusters are predicted from which key (format 2.4, `predict.rs`), chosen while the
//! clusters are built: cluster i decides once every earlier cluster has, from the keys they
//! left, by the estimated cost of its coefficients with and without each key.
//!
//! Workers take clusters in index order, so cluster i waits only for clusters already being
//! built, and only for the step after their PCA (their coefficients), not for their CSPECK.

use crate::model::KeyCoefs;
use crate::predict;
use nalgebra::{DMatrix, DMatrixView};
use std::sync::{Arc, Condvar, Mutex};

/// Keys kept to predict from: the latest ones, which for a looping motion include the first
/// cluster for as long as it keeps predicting the others (no new key is made then).
const KEYS_KEPT: usize = 4;

/// A prediction must save at least this fraction of the estimated coefficient bits.
const MIN_SAVING: f64 = 0.1;

/// A key with fewer signals than this fraction of a cluster's does not predict it: the cluster
/// becomes a key itself. Without this rule cow looped 49 times (9 996 frames) was predicted
/// entirely from its first cluster, 79 frames and 147 signals against the others' 220: its
/// prefixes at KG 0.3 / 0.1 % cost 2.70 / 4.20 bpfv; with it (two keys) 0.96 / 1.43, against
/// 1.41 / 2.88 without prediction (docs/experiments.md, 2026-12-22).
const MIN_KEY_SIGNALS: f64 = 0.8;

/// A predicted cluster's choice: its key, the coded weights and the weights as decoded, the
/// key's final coefficients and the key as the cluster's last kept plane sees it.
pub(super) struct Chosen {
    pub key: u16,
    pub blob: Vec<u8>,
    pub weights: Vec<f64>,
    pub coefs: Arc<KeyCoefs>,
    pub seen: Arc<KeyCoefs>,
}

/// `key` truncated to threshold `t` (`predict::truncate`).
fn truncated(key: &KeyCoefs, t: f64) -> KeyCoefs {
    let bands = key.bands.iter().map(|b| b.as_ref().map(|b| b.iter().map(|&e| predict::truncate(e, t)).collect())).collect();
    KeyCoefs { bands, signals: key.signals }
}

/// The decisions of one candidate's clusters, as they are made.
pub(super) struct Keys {
    enabled: bool,
    state: Mutex<State>,
    ready: Condvar,
}

struct State {
    /// Clusters 0..decided have decided.
    decided: usize,
    /// Decisions of clusters at or after `decided` that came early (a worker ahead).
    early: Vec<(usize, Option<Arc<KeyCoefs>>)>,
    /// The latest keys, oldest first.
    kept: Vec<(u16, Arc<KeyCoefs>)>,
}

impl Keys {
    /// `enabled`: whether clusters may be predicted at all (embedded coders, more than one
    /// cluster, not turned off).
    pub fn new(enabled: bool) -> Keys {
        Keys { enabled, state: Mutex::new(State { decided: 0, early: Vec::new(), kept: Vec::new() }), ready: Condvar::new() }
    }

    /// Cluster `i`'s choice for its weighted coefficients `y` (per band, c channels one after
    /// another), of which only the planes down to threshold `coarse` are kept (a budget's
    /// design; 1 for all): the key whose prediction lowers the estimated bits most, if by
    /// enough. The prediction is fitted to the key as the decoder has it at that last plane
    /// (truncated to `coarse`), so the file's final reconstruction has no prediction error.
    /// Waits for clusters 0..i. The caller must then call [`Publish::key`] or drop the
    /// [`Publish`].
    pub fn choose(&self, i: usize, y: &[Vec<f64>], c: usize, coarse: f64) -> (Option<Chosen>, Publish<'_>) {
        let guard = Publish { keys: self, i, done: false };
        if !self.enabled || c == 0 {
            return (None, guard);
        }
        let kept = {
            let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
            while st.decided < i {
                st = self.ready.wait(st).unwrap_or_else(|e| e.into_inner());
            }
            st.kept.clone()
        };
        let own = bits(y, None, coarse);
        let mut best: Option<(f64, Chosen)> = None;
        for (key, coefs) in kept.iter().rev() {
            if (coefs.signals as f64) < MIN_KEY_SIGNALS * c as f64 {
                continue;
            }
            // The key's coefficients are integers, which truncation at threshold 1 (every
            // level kept) leaves as they are: no copy then (5 MB per worker on cow).
            let seen = if coarse <= 1.0 { coefs.clone() } else { Arc::new(truncated(coefs, coarse)) };
            let Some((blob, weights)) = fit(y, c, &seen, coarse) else { continue };
            let cost = bits(y, Some((&seen, &weights, c)), coarse) + 8.0 * blob.len() as f64;
            if cost < own * (1.0 - MIN_SAVING) && best.as_ref().is_none_or(|b| cost < b.0) {
                best = Some((cost, Chosen { key: *key, blob, weights, coefs: coefs.clone(), seen }));
            }
        }
        (best.map(|b| b.1), guard)
    }

    fn decide(&self, i: usize, key: Option<Arc<KeyCoefs>>) {
        let mut st = self.state.lock().unwrap_or_else(|e| e.into_inner());
        st.early.push((i, key));
        loop {
            let next = st.decided;
            let Some(at) = st.early.iter().position(|e| e.0 == next) else { break };
            let (k, coefs) = st.early.swap_remove(at);
            if let Some(coefs) = coefs {
                st.kept.push((k as u16, coefs));
                if st.kept.len() > KEYS_KEPT {
                    st.kept.remove(0);
                }
            }
            st.decided += 1;
        }
        drop(st);
        self.ready.notify_all();
    }
}

/// A cluster's pending decision: [`Publish::key`] makes it a key with these coefficients;
/// dropped unpublished, it is not one (predicted, or failed: later clusters must not wait).
pub(super) struct Publish<'a> {
    keys: &'a Keys,
    i: usize,
    done: bool,
}

impl Publish<'_> {
    /// The cluster is a key with final coefficients `coefs` (if predictions are enabled).
    pub fn key(mut self, coefs: impl FnOnce() -> KeyCoefs) {
        self.done = true;
        let coefs = self.keys.enabled.then(|| Arc::new(coefs()));
        self.keys.decide(self.i, coefs);
    }
}

impl Drop for Publish<'_> {
    fn drop(&mut self) {
        if !self.done {
            self.keys.decide(self.i, None);
        }
    }
}

/// Least-squares weights W (c_key x c) predicting `y` from the key's coefficients, coded at the
/// precision a quantizer `coarse` times the step needs; `None` if the key has no coefficients.
fn fit(y: &[Vec<f64>], c: usize, key: &KeyCoefs, coarse: f64) -> Option<(Vec<u8>, Vec<f64>)> {
    let ck = key.signals;
    if ck == 0 || ck.checked_mul(c)? > u16::MAX as usize {
        return None;
    }
    let mut g = DMatrix::<f64>::zeros(ck, ck);
    let mut b = DMatrix::<f64>::zeros(ck, c);
    let mut count = 0usize;
    for (yb, kb) in y.iter().zip(&key.bands) {
        let Some(kb) = kb else { continue };
        let len = yb.len() / c;
        if kb.len() != ck * len {
            return None;
        }
        count += len;
        // Channel-major slices are column-major matrices (len x ck and len x c).
        let k = DMatrixView::from_slice(kb, len, ck);
        let yv = DMatrixView::from_slice(yb, len, c);
        g.gemm_tr(1.0, &k, &k, 1.0);
        b.gemm_tr(1.0, &k, &yv, 1.0);
    }
    if count == 0 {
        return None;
    }
    let rms: Vec<f64> = (0..ck).map(|i| (g[(i, i)] / count as f64).sqrt() / coarse).collect();
    // A ridge far below the key's energies keeps the solve defined for dependent signals.
    let ridge = 1e-9 * (0..ck).map(|i| g[(i, i)]).sum::<f64>() / ck as f64;
    for i in 0..ck {
        g[(i, i)] += ridge.max(f64::MIN_POSITIVE);
    }
    let w = g.cholesky()?.solve(&b);
    let flat: Vec<f64> = (0..ck).flat_map(|i| (0..c).map(move |j| (i, j))).map(|(i, j)| w[(i, j)]).collect();
    Some(predict::encode_weights(&flat, &rms, c))
}

/// Estimated CSPECK bits of the coefficients `y`, or of their residual after the prediction
/// `(key, weights, c)`, quantized `coarse` times coarser than the step: 2 + log2 |q| per
/// nonzero coefficient (a significance, a sign and its magnitude bits; zeros in runs cost next
/// to nothing).
fn bits(y: &[Vec<f64>], pred: Option<(&KeyCoefs, &[f64], usize)>, coarse: f64) -> f64 {
    let cost = |r: &[f64]| r.iter().map(|v| (v / coarse).abs().floor()).filter(|&q| q >= 1.0).map(|q| 2.0 + q.log2()).sum::<f64>();
    let mut total = 0.0;
    for (b, yb) in y.iter().enumerate() {
        let Some((Some(kb), w, c)) = pred.map(|(key, w, c)| (key.bands.get(b).and_then(Option::as_ref), w, c)) else {
            total += cost(yb);
            continue;
        };
        // The residual a block of channels at a time (not a copy of the band).
        let len = yb.len() / c.max(1);
        for j0 in (0..c).step_by(RESIDUAL_BLOCK) {
            let js = j0..(j0 + RESIDUAL_BLOCK).min(c);
            let mut r = yb[js.start * len..js.end * len].to_vec();
            predict::add_prediction(&mut r, kb, &predict::weight_columns(w, c, js.clone(), -1.0), js.len(), 1.0);
            total += cost(&r);
        }
    }
    total
}

/// Channels of a residual estimated at once by [`bits`].
const RESIDUAL_BLOCK: usize = 64;
