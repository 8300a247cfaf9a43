//! A critically sampled multilevel lifting transform on the mesh graph: the default spatial
//! transform (the paper's SGWT is 5x redundant; this one keeps N coefficients per signal).
//!
//! Based on: W. Sweldens, "The lifting scheme" (1996); graph lifting as in Narang & Ortega,
//! "Lifting based wavelet transforms on graphs" (APSIPA 2009); the split rule measured in
//! `shared/notes/reference-rd.md` (the coarse set is a maximal independent set).
//!
//! Per level, on the current vertex set and graph:
//! 1. split: even = a greedy maximal independent set taken in locality order; odd = the rest.
//!    Every odd vertex then has at least one even neighbour (maximality), and the coarse set is
//!    about a quarter of the vertices on triangle meshes;
//! 2. predict: d_o = x_o - mean of x_e over the even neighbours e of o. With
//!    [`Predict::Staged`] (the default since format 2.2) an odd vertex with a single even
//!    neighbour, whose prediction would be that one value, is predicted from the mean over its
//!    even neighbour and its odd neighbours that have two or more even neighbours (their values,
//!    which the inverse restores first). Measured, KG % at 1.21 / 2.68 / 5.74 bpfv (`dms encode
//!    --bpfv R`): cow 0.3847 / 0.1452 / 0.0338 -> 0.3738 / 0.1415 / 0.0326, horse-gallop 0.2506 /
//!    0.0673 / 0.0117 -> 0.2265 / 0.0620 / 0.0109, samba 0.1453 / 0.0549 / 0.0165 -> 0.1338 /
//!    0.0517 / 0.0155. Three stages (odds with 2 even neighbours also from those with 3 or more)
//!    gave cow 0.3794 at 1.21, and weighting the even neighbour twice 0.3737: not kept;
//! 3. update: x_e += 1/2 * mean of d_o over the odd neighbours o of e (keeps the coarse
//!    signal's local average, so the coarse band is a smoothed, not aliased, signal);
//! 4. the next level works on the evens, two evens being neighbours when they share an odd
//!    neighbour.
//!
//! Bands, coarsest first: the last level's evens, then the odds of the last level, ..., the
//! odds of level 1. Everything is derived from connectivity alone, so the decoder rebuilds it.
//! The inverse undoes the steps in reverse order; it is exact up to floating-point rounding.

use crate::graph::Laplacian;

/// How odd vertices are predicted (module docs, step 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Predict {
    /// From their even neighbours only (formats up to 2.1).
    Even,
    /// Odds with one even neighbour also from their better-supported odd neighbours (2.2).
    Staged,
}

/// Vertices that are lifted together, each with the neighbours it reads (CSR lists of ids).
struct Step {
    set: Vec<u32>,
    ptr: Vec<u32>,
    nbr: Vec<u32>,
}

/// One level: the odd vertices (in band order), their prediction steps in the order the inverse
/// runs them, and the evens with their odd neighbours (update).
struct Level {
    odd: Vec<u32>,
    predict: Vec<Step>,
    update: Step,
}

/// The lifting structure of one mesh.
pub struct Lifting {
    n: usize,
    levels: Vec<Level>,
    /// Vertex ids of every band in coefficient order (coarsest band first).
    bands: Vec<Vec<u32>>,
}

impl Lifting {
    /// Builds up to `levels` levels; stops early when the coarse set stops shrinking.
    /// `order` is the locality order of all N vertices (graph::cuthill_mckee).
    pub fn new(graph: &Laplacian, order: &[u32], levels: usize, predict: Predict) -> Lifting {
        let n = graph.n();
        let mut rank = vec![0u32; n];
        for (k, &v) in order.iter().enumerate() {
            rank[v as usize] = k as u32;
        }
        // Current level's vertex set (in locality order) and its adjacency.
        let mut active: Vec<u32> = order.to_vec();
        let mut adj: Vec<Vec<u32>> = (0..n).map(|v| graph.neighbors(v).to_vec()).collect();
        let mut built = Vec::new();
        for _ in 0..levels {
            if active.len() < 8 {
                break;
            }
            let mut is_even = vec![false; n];
            let mut blocked = vec![false; n];
            for &v in &active {
                if !blocked[v as usize] {
                    is_even[v as usize] = true;
                    for &u in &adj[v as usize] {
                        blocked[u as usize] = true;
                    }
                }
            }
            let even: Vec<u32> = active.iter().copied().filter(|&v| is_even[v as usize]).collect();
            let odd: Vec<u32> = active.iter().copied().filter(|&v| !is_even[v as usize]).collect();
            if odd.is_empty() || even.len() * 10 > active.len() * 9 {
                break;
            }
            let step = |set: Vec<u32>, reads: &dyn Fn(u32) -> bool| {
                let mut ptr = Vec::with_capacity(set.len() + 1);
                let mut nbr = Vec::new();
                ptr.push(0u32);
                for &v in &set {
                    nbr.extend(adj[v as usize].iter().copied().filter(|&u| reads(u)));
                    ptr.push(nbr.len() as u32);
                }
                Step { set, ptr, nbr }
            };
            // `helps`: the odds predicted from evens alone. Staged, the others (one even
            // neighbour) also read these, so the inverse restores these first.
            let mut helps = vec![false; n];
            for &o in &odd {
                let evens = adj[o as usize].iter().filter(|&&u| is_even[u as usize]).count();
                helps[o as usize] = predict == Predict::Even || evens >= 2;
            }
            let mut steps = vec![step(odd.iter().copied().filter(|&o| helps[o as usize]).collect(), &|u| is_even[u as usize])];
            let lone: Vec<u32> = odd.iter().copied().filter(|&o| !helps[o as usize]).collect();
            if !lone.is_empty() {
                steps.push(step(lone, &|u| is_even[u as usize] || helps[u as usize]));
            }
            let update = step(even.clone(), &|u| !is_even[u as usize]);
            // Coarse graph: evens sharing an odd neighbour.
            let mut next: Vec<Vec<u32>> = vec![Vec::new(); n];
            for &o in &odd {
                let ev: Vec<u32> = adj[o as usize].iter().copied().filter(|&u| is_even[u as usize]).collect();
                for &a in &ev {
                    for &b in &ev {
                        if a != b {
                            next[a as usize].push(b);
                        }
                    }
                }
            }
            for list in &mut next {
                list.sort_unstable_by_key(|&u| rank[u as usize]);
                list.dedup();
            }
            built.push(Level { odd, predict: steps, update });
            adj = next;
            active = even;
        }
        let mut bands = vec![active];
        for l in built.iter().rev() {
            bands.push(l.odd.clone());
        }
        Lifting { n, levels: built, bands }
    }

    /// Number of vertices in every band, coarsest first.
    pub fn band_lens(&self) -> Vec<usize> {
        self.bands.iter().map(Vec::len).collect()
    }

    /// Vertex ids of band `b` in coefficient order.
    pub fn band(&self, b: usize) -> &[u32] {
        &self.bands[b]
    }

    /// In place, c signals vertex-major (`x[v * c + j]`).
    pub fn forward(&self, x: &mut [f64], c: usize) {
        debug_assert_eq!(x.len(), self.n * c);
        for l in &self.levels {
            // Later steps read the values of earlier ones' vertices: predict them first.
            for s in l.predict.iter().rev() {
                lift(x, c, s, -1.0);
            }
            lift(x, c, &l.update, 0.5);
        }
    }

    /// Exact inverse of [`Lifting::forward`], in place: the same steps undone in reverse order.
    pub fn inverse(&self, x: &mut [f64], c: usize) {
        debug_assert_eq!(x.len(), self.n * c);
        for l in self.levels.iter().rev() {
            lift(x, c, &l.update, -0.5);
            for s in &l.predict {
                lift(x, c, s, 1.0);
            }
        }
    }

    /// RMS synthesis gain of every band: sqrt(||W_b||_F^2 / |band|), W_b the inverse restricted
    /// to band b, estimated by Hutchinson probing with `probes` deterministic +-1 vectors. A unit
    /// error on a coefficient of band b costs on average gain^2 in squared signal error.
    pub fn band_gains(&self, probes: usize) -> Vec<f64> {
        let mut seed = 0x9E37_79B9_7F4A_7C15u64;
        let mut gains = Vec::with_capacity(self.bands.len());
        for band in &self.bands {
            let mut total = 0.0;
            for _ in 0..probes.max(1) {
                let mut x = vec![0.0f64; self.n];
                for &v in band {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    x[v as usize] = if seed & 1 == 0 { 1.0 } else { -1.0 };
                }
                self.inverse(&mut x, 1);
                total += x.iter().map(|v| v * v).sum::<f64>();
            }
            gains.push((total / probes.max(1) as f64 / band.len().max(1) as f64).sqrt());
        }
        gains
    }
}

/// One lifting step: every vertex of the step gets `factor` times the mean of its listed
/// neighbours added; vertices without neighbours are left alone.
fn lift(x: &mut [f64], c: usize, s: &Step, factor: f64) {
    let mut acc = vec![0.0f64; c];
    for (i, &v) in s.set.iter().enumerate() {
        let nb = &s.nbr[s.ptr[i] as usize..s.ptr[i + 1] as usize];
        if nb.is_empty() {
            continue;
        }
        mean_into(x, nb, c, &mut acc);
        let row = &mut x[v as usize * c..(v as usize + 1) * c];
        for (r, a) in row.iter_mut().zip(&acc) {
            *r += factor * a;
        }
    }
}

fn mean_into(x: &[f64], nb: &[u32], c: usize, acc: &mut [f64]) {
    acc.iter_mut().for_each(|a| *a = 0.0);
    if nb.is_empty() {
        return;
    }
    for &u in nb {
        let row = &x[u as usize * c..(u as usize + 1) * c];
        for (a, r) in acc.iter_mut().zip(row) {
            *a += r;
        }
    }
    let inv = 1.0 / nb.len() as f64;
    acc.iter_mut().for_each(|a| *a *= inv);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth;

    fn setup(s: &crate::Sequence) -> (Laplacian, Vec<u32>) {
        let l = Laplacian::from_faces(s.vertex_count(), s.faces());
        let order = crate::graph::locality_order(s.vertex_count(), s.faces());
        (l, order)
    }

    #[test]
    fn round_trip_is_exact_to_rounding() {
        let s = synth::twisting_cylinder(20, 16, 1);
        let (l, order) = setup(&s);
        for predict in [Predict::Even, Predict::Staged] {
            let t = Lifting::new(&l, &order, 4, predict);
            assert_eq!(t.band_lens().iter().sum::<usize>(), s.vertex_count());
            assert!(t.band_lens().len() >= 4, "{:?}", t.band_lens());
            let c = 3;
            let x0: Vec<f64> = (0..s.vertex_count() * c).map(|i| ((i * 7919) % 101) as f64 - 50.0).collect();
            let mut x = x0.clone();
            t.forward(&mut x, c);
            t.inverse(&mut x, c);
            let err = x.iter().zip(&x0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-12, "{predict:?}: {err}");
        }
    }

    /// The staged prediction changes only how odds are predicted: same bands, and on a smooth
    /// signal smaller details than the prediction from even neighbours alone.
    #[test]
    fn staged_prediction_leaves_smaller_details() {
        let s = synth::waving_grid(40, 40, 1);
        let (l, order) = setup(&s);
        let (even, staged) = (Lifting::new(&l, &order, 3, Predict::Even), Lifting::new(&l, &order, 3, Predict::Staged));
        assert_eq!(even.bands, staged.bands);
        let detail = |t: &Lifting| {
            let mut x: Vec<f64> = s.frame(0).iter().map(|p| p[2] as f64).collect();
            t.forward(&mut x, 1);
            (1..t.bands.len()).flat_map(|b| t.band(b).iter().map(|&v| x[v as usize].powi(2)).collect::<Vec<_>>()).sum::<f64>()
        };
        let (de, ds) = (detail(&even), detail(&staged));
        // Measured 0.289 against 0.297: a regular grid has few odds with one even neighbour.
        assert!(ds < 0.99 * de, "staged {ds} vs even {de}");
    }

    #[test]
    fn bands_partition_vertices_and_coarse_is_small() {
        let s = synth::waving_grid(30, 30, 1);
        let (l, order) = setup(&s);
        let t = Lifting::new(&l, &order, 4, Predict::Staged);
        let mut seen = vec![false; s.vertex_count()];
        for b in 0..t.band_lens().len() {
            for &v in t.band(b) {
                assert!(!seen[v as usize]);
                seen[v as usize] = true;
            }
        }
        assert!(seen.iter().all(|&x| x));
        let lens = t.band_lens();
        assert!(lens[0] * 20 < s.vertex_count(), "{lens:?}");
    }

    #[test]
    fn smooth_signals_have_small_details() {
        let s = synth::waving_grid(40, 40, 1);
        let (l, order) = setup(&s);
        let t = Lifting::new(&l, &order, 3, Predict::Staged);
        let mut x: Vec<f64> = s.frame(0).iter().map(|p| p[2] as f64).collect();
        let energy: f64 = x.iter().map(|v| v * v).sum();
        t.forward(&mut x, 1);
        let finest = t.band(t.band_lens().len() - 1);
        let detail: f64 = finest.iter().map(|&v| x[v as usize].powi(2)).sum();
        assert!(detail < 0.01 * energy, "{detail} vs {energy}");
    }

    #[test]
    fn disconnected_and_tiny_graphs() {
        let faces = vec![[0, 1, 2], [3, 4, 5]];
        let l = Laplacian::from_faces(7, &faces);
        let order: Vec<u32> = (0..7).collect();
        let t = Lifting::new(&l, &order, 4, Predict::Staged);
        let mut x: Vec<f64> = (0..7).map(|v| v as f64).collect();
        let x0 = x.clone();
        t.forward(&mut x, 1);
        t.inverse(&mut x, 1);
        assert!(x.iter().zip(&x0).all(|(a, b)| (a - b).abs() < 1e-12));
        let g = t.band_gains(4);
        assert!(g.iter().all(|v| v.is_finite() && *v > 0.0));
    }
}
