//! Per-cluster coordinate decorrelation and trajectory PCA (paper eqs. 8-10 and "Step 2").
//!
//! Step 1: the 3x3 PCA of the cluster's mean shape P_k (eq. 10) gives U_k; every frame is
//! rotated into that frame, V' = U_k V.
//! Step 2: per axis, the m x N trajectory matrix T_k (eq. 9; column i is vertex i's trajectory
//! t_i) minus the mean trajectory t_a = (t_1 + ... + t_N) / N is reduced to the p principal
//! trajectories B = (e_1..e_p) of T'_k T'_k^T, and coefficients s_i = B^T (t_i - t_a).
//! Reconstruction is t_i = B s_i + t_a, then V = U_k^T V'.
//! Deviation (the default, `Trajectories::Joint`): one PCA of the 3m-entry trajectories, x, y
//! and z of a vertex stacked ([`group_rows`]); the paper's per-axis PCA stays selectable and is what
//! the SGWT mode uses. Joint coupling pays because one principal motion of an articulated body
//! moves a vertex in several axes at once: on cow (lifting), KG at 1.21 / 2.68 / 5.74 bpfv falls
//! from 0.625 / 0.264 / 0.088 % to 0.391 / 0.148 / 0.035 %.
//!
//! Eigenvectors are made deterministic: sorted by decreasing eigenvalue (ties by index), sign
//! chosen so the entry of largest magnitude is positive.

use nalgebra::{DMatrix, Matrix3, SymmetricEigen};

/// Rows are the principal axes of the cluster's mean shape, largest variance first.
pub type Rotation = [[f64; 3]; 3];

/// Adds every frame of `frames` (frame-major) to `sum` (N positions): the mean shape's sum,
/// frame by frame, so that it can be taken over a cluster read in blocks of frames.
pub fn add_frames(sum: &mut [[f64; 3]], frames: &[[f32; 3]]) {
    let n = sum.len().max(1);
    for frame in frames.chunks_exact(n) {
        for (s, p) in sum.iter_mut().zip(frame) {
            for a in 0..3 {
                s[a] += p[a] as f64;
            }
        }
    }
}

/// U_k from the sum of `m` frames ([`add_frames`]).
pub fn rotation_of_sum(mut mean_shape: Vec<[f64; 3]>, m: usize) -> Rotation {
    let n = mean_shape.len();
    let mut centre = [0.0f64; 3];
    for p in &mut mean_shape {
        for a in 0..3 {
            p[a] /= m.max(1) as f64;
            centre[a] += p[a] / n as f64;
        }
    }
    let mut cov = Matrix3::<f64>::zeros();
    for p in &mean_shape {
        for a in 0..3 {
            for b in 0..3 {
                cov[(a, b)] += (p[a] - centre[a]) * (p[b] - centre[b]);
            }
        }
    }
    let eig = SymmetricEigen::new(cov);
    let order = sorted_desc(eig.eigenvalues.as_slice());
    let mut u = [[0.0; 3]; 3];
    for (r, &j) in order.iter().enumerate() {
        let col: Vec<f64> = eig.eigenvectors.column(j).iter().copied().collect();
        u[r] = fix_sign(&col).try_into().unwrap_or([0.0; 3]);
    }
    // Keep a proper rotation (det +1) so that orientation-sensitive users see no mirror.
    let det = u[0][0] * (u[1][1] * u[2][2] - u[1][2] * u[2][1]) - u[0][1] * (u[1][0] * u[2][2] - u[1][2] * u[2][0])
        + u[0][2] * (u[1][0] * u[2][1] - u[1][1] * u[2][0]);
    if det < 0.0 {
        u[2] = u[2].map(|x| -x);
    }
    if u.iter().flatten().any(|x| !x.is_finite()) {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    u
}

/// Writes frames `frames` (frame-major), the cluster's frames `first..`, into the trajectory
/// matrices (eq. 9; columns = vertices) PCA works on, laid out by group ([`group_rows`]):
/// joint, one 3m x N matrix, axis a in rows a m .. (a + 1) m; per axis, three m x N. A cluster
/// can so be written a block of frames at a time, before its rotation is known (the rotation
/// needs every frame's sum): [`rotate_trajectories`] then turns them into the cluster's frame.
pub fn trajectories_into(out: &mut [DMatrix<f32>; 3], frames: &[[f32; 3]], first: usize, joint: bool) {
    let n = out[0].ncols();
    let m = if joint { out[0].nrows() / 3 } else { out[0].nrows() };
    for (k, frame) in frames.chunks_exact(n.max(1)).enumerate() {
        let f = first + k;
        for (i, p) in frame.iter().enumerate() {
            for a in 0..3 {
                if joint {
                    out[0][(a * m + f, i)] = p[a];
                } else {
                    out[a][(f, i)] = p[a];
                }
            }
        }
    }
}

/// Rotates trajectories written by [`trajectories_into`] by `u` in place: V' = U_k V (eq. 10)
/// at every frame of every vertex, in f64, each result rounded to f32 once.
pub fn rotate_trajectories(out: &mut [DMatrix<f32>; 3], u: &Rotation, joint: bool) {
    let n = out[0].ncols();
    let m = if joint { out[0].nrows() / 3 } else { out[0].nrows() };
    let at = |a: usize, f: usize, i: usize| if joint { (0, (a * m + f, i)) } else { (a, (f, i)) };
    for i in 0..n {
        for f in 0..m {
            let v: [f64; 3] = std::array::from_fn(|a| {
                let (g, ix) = at(a, f, i);
                out[g][ix] as f64
            });
            for (a, row) in u.iter().enumerate() {
                let (g, ix) = at(a, f, i);
                out[g][ix] = (row[0] * v[0] + row[1] * v[1] + row[2] * v[2]) as f32;
            }
        }
    }
}

/// Empty trajectory matrices for [`trajectories_into`]: m frames of n vertices, f32 (the
/// input's precision; the products that read them convert a block of vertices at a time to
/// f64, [`gram`], [`project`]), half the memory of f64: the cluster's largest matrix.
pub fn grouped_zeros(m: usize, n: usize, joint: bool) -> [DMatrix<f32>; 3] {
    let rows = group_rows(m, joint);
    std::array::from_fn(|g| DMatrix::zeros(rows[g], n))
}

/// The mean trajectory of each axis from trajectories laid out as [`trajectories_into`] lays
/// them out.
pub fn grouped_means<T: Sample>(traj: &[DMatrix<T>; 3], joint: bool) -> [Vec<f64>; 3] {
    if !joint {
        return traj.each_ref().map(mean_trajectory);
    }
    // The stacked matrix's rows are x, then y, then z.
    let all = mean_trajectory(&traj[0]);
    let m = all.len() / 3;
    std::array::from_fn(|a| all[a * m..(a + 1) * m].to_vec())
}

/// Subtracts each axis's mean trajectory (`means[a][f]` off axis a at frame f) from
/// trajectories laid out as [`trajectories_into`] lays them out, in place.
pub fn centre_in_place(traj: &mut [DMatrix<f32>; 3], means: &[Vec<f64>; 3], joint: bool) {
    let sub = |col: &mut [f32], mean: &[f64]| col.iter_mut().zip(mean).for_each(|(x, mu)| *x = (*x as f64 - mu) as f32);
    for (g, t) in traj.iter_mut().enumerate() {
        let rows = t.nrows();
        if rows == 0 {
            continue;
        }
        for col in t.as_mut_slice().chunks_exact_mut(rows) {
            if joint {
                let m = rows / 3;
                for (a, mean) in means.iter().enumerate() {
                    sub(&mut col[a * m..(a + 1) * m], mean);
                }
            } else {
                sub(col, &means[g]);
            }
        }
    }
}

/// The mean trajectory t_a: the mean over vertices (columns) of every frame (row).
pub fn mean_trajectory<T: Sample>(t: &DMatrix<T>) -> Vec<f64> {
    let (m, n) = t.shape();
    let mut sum = vec![0.0f64; m];
    for col in t.column_iter() {
        sum.iter_mut().zip(col.iter()).for_each(|(s, &x)| *s += x.into());
    }
    sum.into_iter().map(|s| s / n.max(1) as f64).collect()
}

/// A trajectory entry: the encoder keeps f32 (the input's precision), tests and callers with
/// exact data f64; every product converts to f64.
pub trait Sample: nalgebra::Scalar + Copy + Into<f64> {}
impl Sample for f32 {}
impl Sample for f64 {}

/// Vertices per block of the products over trajectories ([`gram`], [`project`],
/// [`max_abs_projection`]): a block is 3m x 256 f64 (1.5 MB at m = 250), no full-size f64 copy.
const BLOCK: usize = 256;

/// Columns `v0 .. v0 + w` of `t` in f64.
fn block_f64<T: Sample>(t: &DMatrix<T>, v0: usize, w: usize) -> DMatrix<f64> {
    t.columns(v0, w).map(|x| x.into())
}

/// max |B^T T'|, computed a block of vertices at a time: no r x N matrix (at 3030 vertices x
/// 250 frames, joint, 18 MB per worker). B^T is formed once: nalgebra's `tr_mul` works by dot
/// products and took 1.5x the encode's CPU time.
pub fn max_abs_projection<T: Sample>(basis: &DMatrix<f64>, centred: &DMatrix<T>) -> f64 {
    let n = centred.ncols();
    let bt = basis.transpose();
    let mut block = DMatrix::zeros(bt.nrows(), BLOCK.min(n));
    let mut max = 0.0f64;
    for v0 in (0..n).step_by(BLOCK) {
        let w = BLOCK.min(n - v0);
        let mut out = block.columns_mut(0, w);
        out.gemm(1.0, &bt, &block_f64(centred, v0, w), 0.0);
        max = max.max(out.amax());
    }
    max
}

/// Rows of each group of trajectories PCA works on, for clusters of m frames. Per axis (the
/// paper): the three axes, m rows each. Joint: one group of 3m rows, the x, y and z
/// trajectories of a vertex stacked, and two empty groups; its principal trajectories couple
/// the axes, which articulated motion does (a rotating limb moves in x, y and z at once), so
/// fewer components reach the same truncation error (on cow, half as many: 80 against 165 for
/// 0.3 %).
pub fn group_rows(m: usize, joint: bool) -> [usize; 3] {
    if joint {
        [3 * m, 0, 0]
    } else {
        [m; 3]
    }
}

/// Principal trajectories of one centred group: eigenvectors of T' T'^T (rows x rows) as
/// columns, and eigenvalues, largest first; r = min(rows, N) of them. The tests' reference
/// (the encoder goes through [`principal_of_gram`] with its own Gram matrices).
#[cfg(test)]
pub fn principal<T: Sample>(centred: &DMatrix<T>) -> (DMatrix<f64>, Vec<f64>) {
    principal_of_gram(gram(centred), centred.ncols())
}

/// [`principal`] from the group's Gram matrix T' T'^T ([`gram`]) and its vertex count `n`.
pub fn principal_of_gram(g: DMatrix<f64>, n: usize) -> (DMatrix<f64>, Vec<f64>) {
    let m = g.nrows();
    let r = m.min(n);
    if r == 0 {
        return (DMatrix::zeros(m, 0), Vec::new());
    }
    let (values, mut basis) = eigen(g);
    let order = sorted_desc(&values);
    // Column k becomes column order[k], in place (by the permutation's cycles): a copy would
    // be another m x m matrix at the top of a cluster's memory.
    let mut placed = vec![false; m];
    for start in 0..m {
        let mut k = start;
        while !placed[k] {
            placed[k] = true;
            let from = order[k];
            if !placed[from] {
                basis.swap_columns(k, from);
            }
            k = from;
        }
    }
    basis = basis.remove_columns(r, m - r);
    for mut col in basis.column_iter_mut() {
        if flip_sign(col.as_slice()) {
            col.neg_mut();
        }
    }
    let eigenvalues = order.iter().take(r).map(|&j| values[j].max(0.0)).collect();
    (basis, eigenvalues)
}

/// Eigenvalues and eigenvectors (columns) of a symmetric matrix, in no particular order.
/// faer's divide-and-conquer solver where the `faer` feature is on: the 3m x 3m eigensolve is
/// most of an encode, and faer's took 0.17 s against nalgebra's 0.57 s at 768 x 768, 1.05 s
/// against 6.0 s at 1536 x 1536 (`docs/experiments.md`, 2026-12-18). It reads `g` in place and
/// writes the eigenvectors straight into the returned matrix, so that its workspace (three
/// m x m matrices) is the only other memory it holds. faer's QR algorithm would need one
/// instead of three, but took 1.4x the wall time of a smooth 10 000-frame encode for no
/// measurable change in peak memory on real data (`docs/experiments.md`, 2026-12-24).
fn eigen(g: DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
    #[cfg(feature = "faer")]
    {
        use faer::dyn_stack::{MemBuffer, MemStack};
        use faer::linalg::evd::{self, ComputeEigenvectors, SelfAdjointEvdParams};
        let m = g.nrows();
        let params: SelfAdjointEvdParams = faer::Auto::<f64>::auto();
        let mut stack = MemBuffer::new(evd::self_adjoint_evd_scratch::<f64>(m, ComputeEigenvectors::Yes, faer::Par::Seq, params.into()));
        let mut vectors = DMatrix::<f64>::zeros(m, m);
        let mut values = faer::Col::<f64>::zeros(m);
        let solved = evd::self_adjoint_evd(
            faer::MatRef::from_column_major_slice(g.as_slice(), m, m),
            values.as_diagonal_mut(),
            Some(faer::MatMut::from_column_major_slice_mut(vectors.as_mut_slice(), m, m)),
            faer::Par::Seq,
            MemStack::new(&mut stack),
            params.into(),
        );
        if solved.is_ok() {
            return (values.iter().copied().collect(), vectors);
        }
        // faer reports no convergence as an error; nalgebra's solver has the last word then.
        drop((stack, vectors));
        let e = SymmetricEigen::new(g);
        (e.eigenvalues.iter().copied().collect(), e.eigenvectors)
    }
    #[cfg(not(feature = "faer"))]
    {
        let e = SymmetricEigen::new(g);
        (e.eigenvalues.iter().copied().collect(), e.eigenvectors)
    }
}

/// T' T'^T (rows x rows).
pub fn gram<T: Sample>(centred: &DMatrix<T>) -> DMatrix<f64> {
    gram_by_blocks(centred, BLOCK)
}

/// T' T'^T as the sum over blocks of `block` vertices (T'^T in full would double the
/// cluster's largest matrix: 1 000 000 vertices x 100 frames, 2.4 GB).
fn gram_by_blocks<T: Sample>(centred: &DMatrix<T>, block: usize) -> DMatrix<f64> {
    let (rows, n) = centred.shape();
    let mut g = DMatrix::zeros(rows, rows);
    for v0 in (0..n).step_by(block.max(1)) {
        let b = block_f64(centred, v0, block.max(1).min(n - v0));
        g.gemm(1.0, &b, &b.transpose(), 1.0);
    }
    g
}

/// s = B^T T' (p x N for a basis of p columns), a block of vertices at a time.
pub fn project<T: Sample>(basis: &DMatrix<f64>, centred: &DMatrix<T>) -> DMatrix<f64> {
    let (p, n) = (basis.ncols(), centred.ncols());
    let mut s = vec![0.0; p * n];
    project_into(basis, centred, &mut s, p, 0);
    DMatrix::from_vec(p, n, s)
}

/// [`project`] written vertex-major into rows of `stride` values: coefficient j of vertex v
/// at `out[v * stride + col0 + j]`. Several groups' coefficients then share one signal
/// array with no p x N matrix per group (5 MB per worker at cow's 220 components).
pub fn project_into<T: Sample>(basis: &DMatrix<f64>, centred: &DMatrix<T>, out: &mut [f64], stride: usize, col0: usize) {
    let (p, n) = (basis.ncols(), centred.ncols());
    if p == 0 {
        return;
    }
    let bt = basis.transpose();
    let mut block = DMatrix::zeros(p, BLOCK.min(n));
    for v0 in (0..n).step_by(BLOCK) {
        let w = BLOCK.min(n - v0);
        let mut s = block.columns_mut(0, w);
        s.gemm(1.0, &bt, &block_f64(centred, v0, w), 0.0);
        for (k, col) in s.column_iter().enumerate() {
            let at = (v0 + k) * stride + col0;
            out[at..at + p].copy_from_slice(col.as_slice());
        }
    }
}

/// Coefficients of one group as the decoder holds them: p x N, any strides.
pub type Coefs<'a, T> = nalgebra::DMatrixView<'a, T, nalgebra::Dyn, nalgebra::Dyn>;

/// Vertices per block of [`synthesize`]: a block's trajectories (3m x 256 f32, 680 KB for
/// m = 222) stay in L2 between the product and the un-rotation that reads them.
const VERTEX_BLOCK: usize = 256;

/// The decoder's synthesis of a cluster: centred trajectories in the rotated frame,
/// T_g = B_g S_g (one 3m x N product whose rows a m .. (a + 1) m are axis a when `joint`, else
/// three m x N), plus the mean trajectories, rotated back, V = U^T (T + t_a), into frame-major
/// f32 positions `out` (m N of them).
///
/// In f32 (the output is f32; single precision halves the product's time and memory), by
/// blocks of frames x vertices so that no full-size T exists, and the frames split across the
/// available cores (one thread where there are none, as on wasm32). A group whose basis does
/// not match its coefficients (not received yet) contributes zero. Tests only: the decoder
/// synthesizes ranges of frames ([`synthesize_range`]).
#[cfg(test)]
pub fn synthesize(bases: &[DMatrix<f32>; 3], coefs: &[Coefs<'_, f32>; 3], means: &[Vec<f64>; 3], u: &Rotation, joint: bool, out: &mut [[f32; 3]]) {
    synthesize_range(bases, coefs, means, u, joint, 0..means[0].len(), out);
}

/// Frames `frames` (within 0..m) of [`synthesize`]'s output into `out` (`frames.len() * N`
/// positions), bit for bit what `synthesize` writes there: every frame's arithmetic is the same
/// whatever range of frames it is computed with.
pub fn synthesize_range(
    bases: &[DMatrix<f32>; 3],
    coefs: &[Coefs<'_, f32>; 3],
    means: &[Vec<f64>; 3],
    u: &Rotation,
    joint: bool,
    frames: std::ops::Range<usize>,
    out: &mut [[f32; 3]],
) {
    let m = means[0].len();
    let n = coefs[0].ncols();
    let b = frames.len();
    if b == 0 || frames.end > m || n == 0 || out.len() < b * n || means.iter().any(|mu| mu.len() != m) {
        return;
    }
    let live = live_groups(bases, coefs, m, joint);
    // A thread costs tens of microseconds: a small range is synthesized here.
    let threads = if b * n < PARALLEL_POSITIONS { 1 } else { crate::model::cores().min(b) };
    let per = b.div_ceil(threads);
    let run = |f0: usize, out: &mut [[f32; 3]]| {
        let f0 = frames.start + f0;
        synthesize_frames(bases, coefs, &live, means, u, joint, f0..(f0 + per).min(frames.end), out)
    };
    if threads <= 1 {
        run(0, &mut out[..b * n]);
    } else {
        std::thread::scope(|s| {
            let mut chunks = out[..b * n].chunks_mut(per * n).enumerate();
            let first = chunks.next();
            for (t, chunk) in chunks {
                s.spawn(move || run(t * per, chunk));
            }
            if let Some((_, chunk)) = first {
                run(0, chunk);
            }
        });
    }
}

/// Positions (frames x vertices) from which [`synthesize`] splits its frames across threads.
const PARALLEL_POSITIONS: usize = 1 << 14;

/// The smallest dimension nalgebra's gemm hands to matrixmultiply (its `SMALL_DIM` is 5).
const GEMM_MIN: usize = 6;

/// Which groups take part: a group whose basis does not match its coefficients (not received
/// yet) contributes zero.
fn live_groups(bases: &[DMatrix<f32>; 3], coefs: &[Coefs<'_, f32>; 3], m: usize, joint: bool) -> [bool; 3] {
    let rows = group_rows(m, joint);
    let n = coefs[0].ncols();
    std::array::from_fn(|g| bases[g].nrows() == rows[g] && bases[g].ncols() > 0 && bases[g].ncols() == coefs[g].nrows() && coefs[g].ncols() == n)
}

/// [`synthesize`] for the frames `fr` into `out` (those frames' positions).
#[allow(clippy::too_many_arguments)]
fn synthesize_frames(
    bases: &[DMatrix<f32>; 3],
    coefs: &[Coefs<'_, f32>; 3],
    live: &[bool; 3],
    means: &[Vec<f64>; 3],
    u: &Rotation,
    joint: bool,
    fr: std::ops::Range<usize>,
    out: &mut [[f32; 3]],
) {
    let (m, n, b) = (means[0].len(), coefs[0].ncols(), fr.len());
    // This thread's rows of each basis: frames fr of every axis the group holds.
    let axes: &[usize] = if joint { &[0, 1, 2] } else { &[0] };
    let groups = if joint { 1 } else { 3 };
    // Every product has at least GEMM_MIN rows, columns and inner terms (zero padding, exact):
    // nalgebra's gemm runs its own loops below that, with other rounding, and a frame must come
    // out bit for bit the same whether synthesized alone or with its cluster.
    let sub: Vec<DMatrix<f32>> = (0..groups)
        .map(|g| {
            let cols = if live[g] { bases[g].ncols() } else { 0 };
            let mut d = DMatrix::zeros((axes.len() * b).max(GEMM_MIN), if cols > 0 { cols.max(GEMM_MIN) } else { 0 });
            for (k, &a) in axes.iter().enumerate() {
                d.view_mut((k * b, 0), (b, cols)).copy_from(&bases[g].view((a * m + fr.start, 0), (b, cols)));
            }
            d
        })
        .collect();
    let mut t: Vec<DMatrix<f32>> = sub.iter().map(|d| DMatrix::zeros(d.nrows(), VERTEX_BLOCK)).collect();
    let mut padded = DMatrix::<f32>::zeros(0, 0);
    for v0 in (0..n).step_by(VERTEX_BLOCK) {
        let nb = VERTEX_BLOCK.min(n - v0);
        let wide = nb.max(GEMM_MIN);
        for (g, (d, tg)) in sub.iter().zip(&mut t).enumerate() {
            let mut tv = tg.columns_mut(0, wide);
            if d.ncols() == 0 {
                tv.fill(0.0);
            } else if d.ncols() == coefs[g].nrows() && wide == nb {
                tv.gemm(1.0, d, &coefs[g].columns(v0, nb), 0.0);
            } else {
                padded.resize_mut(d.ncols(), wide, 0.0);
                padded.fill(0.0);
                padded.view_mut((0, 0), (coefs[g].nrows(), nb)).copy_from(&coefs[g].columns(v0, nb));
                tv.gemm(1.0, d, &padded, 0.0);
            }
        }
        // Axis a of block vertex i at frame f is data[a][i * stride + offset[a] + f].
        let stride = t[0].nrows();
        let data: [&[f32]; 3] = std::array::from_fn(|a| t[if joint { 0 } else { a }].as_slice());
        let offset: [usize; 3] = std::array::from_fn(|a| if joint { a * b } else { 0 });
        // Sixteen vertices at a time: their 48 trajectory cache lines stay in L1 across frames.
        for i0 in (0..nb).step_by(16) {
            let i1 = (i0 + 16).min(nb);
            for f in 0..b {
                let mu = [means[0][fr.start + f], means[1][fr.start + f], means[2][fr.start + f]];
                for (i, o) in (i0..i1).zip(&mut out[f * n + v0 + i0..f * n + v0 + i1]) {
                    let v: [f64; 3] = std::array::from_fn(|a| f64::from(data[a][i * stride + offset[a] + f]) + mu[a]);
                    *o = std::array::from_fn(|c| (u[0][c] * v[0] + u[1][c] * v[1] + u[2][c] * v[2]) as f32);
                }
            }
        }
    }
}

/// Modified Gram-Schmidt on the columns, in place; a column that collapses becomes zero.
/// Both encoder and decoder apply it to the dequantized basis, in the same order, so they agree.
/// Tests only: the codec orthonormalizes column ranges ([`orthonormalize_columns`]).
#[cfg(test)]
pub fn orthonormalize(b: &mut DMatrix<f64>) {
    orthonormalize_columns(b, 0..b.ncols());
}

/// Gram-Schmidt of the columns in `cols` against every earlier column (which must already be
/// orthonormal): applied piece by piece in column order it gives exactly the batch result.
pub fn orthonormalize_columns(b: &mut DMatrix<f64>, cols: std::ops::Range<usize>) {
    let rows = b.nrows();
    let data = b.as_mut_slice();
    // Four partial sums so that the reduction vectorizes (the order is fixed, so encoder and
    // decoder still agree bit for bit).
    let dot = |x: &[f64], y: &[f64]| {
        let mut acc = [0.0f64; 4];
        let (xc, yc) = (x.chunks_exact(4), y.chunks_exact(4));
        let tail: f64 = xc.remainder().iter().zip(yc.remainder()).map(|(a, b)| a * b).sum();
        for (a, b) in xc.zip(yc) {
            for k in 0..4 {
                acc[k] += a[k] * b[k];
            }
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
    };
    for j in cols {
        let (done, rest) = data.split_at_mut(j * rows);
        let cj = &mut rest[..rows];
        for ck in done.chunks_exact(rows) {
            let d = dot(cj, ck);
            for (x, y) in cj.iter_mut().zip(ck) {
                *x -= d * y;
            }
        }
        let nrm = dot(cj, cj).sqrt();
        let scale = if nrm > 1e-12 { 1.0 / nrm } else { 0.0 };
        cj.iter_mut().for_each(|x| *x *= scale);
    }
}

fn sorted_desc(v: &[f64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[b].total_cmp(&v[a]).then(a.cmp(&b)));
    idx
}

fn fix_sign(col: &[f64]) -> Vec<f64> {
    if flip_sign(col) {
        col.iter().map(|x| -x).collect()
    } else {
        col.to_vec()
    }
}

/// Whether a vector's sign is flipped by the convention: its largest entry (the first of equal
/// ones) made positive.
fn flip_sign(col: &[f64]) -> bool {
    let mut best = 0usize;
    for (i, x) in col.iter().enumerate() {
        if x.abs() > col[best].abs() + 1e-12 {
            best = i;
        }
    }
    col.get(best).copied().unwrap_or(0.0) < 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    // The whole-cluster, per-axis forms the block-wise ones above are checked against.

    /// U_k from the mean shape of the `m` frames in `frames` (frame-major, `m * n` positions).
    fn rotation(frames: &[[f32; 3]], n: usize) -> Rotation {
        let m = frames.len() / n.max(1);
        let mut mean_shape = vec![[0.0f64; 3]; n];
        add_frames(&mut mean_shape, frames);
        rotation_of_sum(mean_shape, m)
    }

    /// The three m x N trajectory matrices (eq. 9) of the rotated frames, columns = vertices.
    fn trajectories(frames: &[[f32; 3]], n: usize, u: &Rotation) -> [DMatrix<f64>; 3] {
        let m = frames.len() / n.max(1);
        let mut t = [DMatrix::zeros(m, n), DMatrix::zeros(m, n), DMatrix::zeros(m, n)];
        for f in 0..m {
            for (i, p) in frames[f * n..(f + 1) * n].iter().enumerate() {
                let v = [p[0] as f64, p[1] as f64, p[2] as f64];
                for a in 0..3 {
                    t[a][(f, i)] = u[a][0] * v[0] + u[a][1] * v[1] + u[a][2] * v[2];
                }
            }
        }
        t
    }

    /// Subtracts the mean trajectory t_a (the mean over vertices of every frame, length m).
    fn mean_centre(t: &DMatrix<f64>) -> (Vec<f64>, DMatrix<f64>) {
        let mean = mean_trajectory(t);
        let centred = subtract_mean(t, &mean);
        (mean, centred)
    }

    /// T - t_a 1^T: `mean[f]` off every entry of row f (the encoder also centres with the
    /// decoder's dequantized means).
    fn subtract_mean(t: &DMatrix<f64>, mean: &[f64]) -> DMatrix<f64> {
        let mut centred = t.clone();
        for mut col in centred.column_iter_mut() {
            for (x, mu) in col.iter_mut().zip(mean) {
                *x -= mu;
            }
        }
        centred
    }

    /// The trajectory matrices PCA works on, from the three centred axes (m x N each). Per axis
    /// (the paper): the three axes. Joint: one 3m x N matrix, the x, y and z trajectories of a
    /// vertex stacked, and two empty groups; its principal trajectories couple the axes, which
    /// articulated motion does (a rotating limb moves in x, y and z at once), so fewer components
    /// reach the same truncation error (on cow, half as many: 80 against 165 for 0.3 %).
    fn groups(centred: [DMatrix<f64>; 3], joint: bool) -> [DMatrix<f64>; 3] {
        if !joint {
            return centred;
        }
        let (m, n) = centred[0].shape();
        let mut stacked = DMatrix::zeros(3 * m, n);
        for (a, t) in centred.iter().enumerate() {
            stacked.rows_mut(a * m, m).copy_from(t);
        }
        [stacked, DMatrix::zeros(0, n), DMatrix::zeros(0, n)]
    }

    use crate::synth;

    /// A twisting cylinder, its vertex count, its rotation U and its rotated trajectories.
    fn cylinder(rings: usize, segments: usize, frames: usize) -> (crate::Sequence, usize, Rotation, [DMatrix<f64>; 3]) {
        let s = synth::twisting_cylinder(rings, segments, frames);
        let n = s.vertex_count();
        let u = rotation(s.positions(), n);
        let t = trajectories(s.positions(), n, &u);
        (s, n, u, t)
    }

    /// Axis `a` (m x N) of the centred trajectories `t` (three m x N, or one 3m x N).
    fn axis(t: &[DMatrix<f64>], m: usize, a: usize) -> nalgebra::DMatrixView<'_, f64> {
        if t.len() == 1 {
            t[0].rows(a * m, m)
        } else {
            t[a].rows(0, m)
        }
    }

    #[test]
    fn rotation_is_orthonormal_proper() {
        let s = synth::twisting_cylinder(12, 16, 10);
        let u = rotation(s.positions(), s.vertex_count());
        for a in 0..3 {
            for b in 0..3 {
                let d: f64 = (0..3).map(|k| u[a][k] * u[b][k]).sum();
                assert!((d - if a == b { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
        // The cylinder's long axis (z, length 2) is the largest-variance direction.
        assert!(u[0][2].abs() > 0.9, "{u:?}");
    }

    #[test]
    fn full_rank_pca_is_exact_and_truncation_error_is_eigen_tail() {
        let (s, n, u, t) = cylinder(10, 12, 16);
        for joint in [false, true] {
            let (mut means, mut centred): (Vec<Vec<f64>>, Vec<DMatrix<f64>>) = (Vec::new(), Vec::new());
            for ta in &t {
                let (mu, c) = mean_centre(ta);
                means.push(mu);
                centred.push(c);
            }
            let means: [Vec<f64>; 3] = means.try_into().unwrap();
            let centred: [DMatrix<f64>; 3] = centred.try_into().unwrap();
            let grp = groups(centred.clone(), joint);
            assert_eq!(grp.each_ref().map(|g| g.nrows()), group_rows(16, joint));
            let pcs = grp.each_ref().map(principal);
            let total: f64 = grp.iter().map(|g| g.norm_squared()).sum();
            for p in [0, 2, 5, 16] {
                let bases = pcs.each_ref().map(|(b, _)| b.columns(0, p.min(b.ncols())).clone_owned());
                let coefs: [DMatrix<f64>; 3] = std::array::from_fn(|g| project(&bases[g], &grp[g]));
                let r: Vec<DMatrix<f64>> = (0..if joint { 1 } else { 3 }).map(|g| &bases[g] * &coefs[g]).collect();
                let err: f64 = (0..3).map(|a| (axis(&r, 16, a) - &centred[a]).norm_squared()).sum();
                let tail: f64 = pcs.iter().map(|(b, e)| e[p.min(b.ncols())..].iter().sum::<f64>()).sum();
                assert!((err - tail).abs() <= 1e-9 * total.max(1e-30) + 1e-20, "joint {joint}, p={p}: {err} vs {tail}");
                if p == 16 {
                    // The decoder's f32 synthesis, in vertex blocks and frame ranges.
                    let b32 = bases.each_ref().map(|b| b.map(|v| v as f32));
                    let c32 = coefs.each_ref().map(|c| c.map(|v| v as f32));
                    let views = c32.each_ref().map(|c| Coefs::from_slice_with_strides(c.as_slice(), c.nrows(), n, 1, c.nrows()));
                    let mut out = vec![[0.0f32; 3]; s.positions().len()];
                    synthesize(&b32, &views, &means, &u, joint, &mut out);
                    for (a, b) in out.iter().zip(s.positions()) {
                        for k in 0..3 {
                            assert!((a[k] - b[k]).abs() < 1e-5, "joint {joint}: {a:?} vs {b:?}");
                        }
                    }
                }
            }
            // Joint PCA is the better subspace: with as many components in all, no more error.
            if joint {
                let axis_tail: f64 = t.iter().map(|ta| principal(&mean_centre(ta).1).1[2..].iter().sum::<f64>()).sum();
                assert!(pcs[0].1[6..].iter().sum::<f64>() <= axis_tail * (1.0 + 1e-9));
            }
        }
    }

    #[test]
    fn synthesis_of_the_first_columns_is_the_zero_padded_synthesis() {
        // The decoder synthesizes only the components whose basis column has arrived
        // (model::Synthesis); the others, zero in basis and coefficients, change nothing.
        let (_, n, u, t) = cylinder(40, 12, 21);
        let means: [Vec<f64>; 3] = std::array::from_fn(|a| mean_centre(&t[a]).0);
        for joint in [false, true] {
            let grp = groups(std::array::from_fn(|a| mean_centre(&t[a]).1), joint);
            let full: [DMatrix<f32>; 3] = std::array::from_fn(|g| principal(&grp[g]).0.columns(0, grp[g].nrows().min(9)).map(|v| v as f32));
            for r in [0, 1, 6] {
                let padded = full.each_ref().map(|b| {
                    let mut b = b.clone();
                    b.columns_mut(r.min(b.ncols()), b.ncols() - r.min(b.ncols())).fill(0.0);
                    b
                });
                let coefs: [DMatrix<f32>; 3] = std::array::from_fn(|g| padded[g].transpose() * grp[g].map(|v| v as f32));
                let first = padded.each_ref().map(|b| b.columns(0, r.min(b.ncols())).into_owned());
                let views = coefs.each_ref().map(|c| Coefs::from_slice_with_strides(c.as_slice(), c.nrows(), n, 1, c.nrows()));
                let cut = std::array::from_fn(|g| Coefs::from_slice_with_strides(coefs[g].as_slice(), first[g].ncols(), n, 1, coefs[g].nrows()));
                let (mut whole, mut short) = (vec![[0.0f32; 3]; 21 * n], vec![[0.0f32; 3]; 21 * n]);
                synthesize(&padded, &views, &means, &u, joint, &mut whole);
                synthesize(&first, &cut, &means, &u, joint, &mut short);
                assert_eq!(whole, short, "joint {joint}, {r} columns");
            }
        }
    }

    /// The threaded synthesis equals one thread doing every frame, and a group without its
    /// basis (not received yet) adds nothing.
    #[test]
    fn synthesis_threads_and_missing_groups() {
        let (_, n, u, t) = cylinder(40, 12, 21);
        let means: [Vec<f64>; 3] = std::array::from_fn(|a| mean_centre(&t[a]).0);
        for joint in [false, true] {
            let grp = groups(std::array::from_fn(|a| mean_centre(&t[a]).1), joint);
            let bases: [DMatrix<f32>; 3] = std::array::from_fn(|g| principal(&grp[g]).0.columns(0, grp[g].nrows().min(4)).map(|v| v as f32));
            let coefs: [DMatrix<f32>; 3] = std::array::from_fn(|g| bases[g].transpose() * grp[g].map(|v| v as f32));
            let views = coefs.each_ref().map(|c| Coefs::from_slice_with_strides(c.as_slice(), c.nrows(), n, 1, c.nrows()));
            let live = [true, !joint, !joint];
            let (mut threaded, mut single) = (vec![[0.0f32; 3]; 21 * n], vec![[0.0f32; 3]; 21 * n]);
            synthesize(&bases, &views, &means, &u, joint, &mut threaded);
            synthesize_frames(&bases, &views, &live, &means, &u, joint, 0..21, &mut single);
            assert_eq!(threaded, single, "joint {joint}");
            // Group 0 missing: per axis, that axis falls back to its mean; jointly, everything does.
            let empty = [DMatrix::zeros(bases[0].nrows(), 0), bases[1].clone(), bases[2].clone()];
            let mut without = vec![[0.0f32; 3]; 21 * n];
            synthesize(&empty, &views, &means, &u, joint, &mut without);
            let only_means = [false, !joint, !joint];
            let mut expect = vec![[0.0f32; 3]; 21 * n];
            synthesize_frames(&bases, &views, &only_means, &means, &u, joint, 0..21, &mut expect);
            assert_eq!(without, expect, "joint {joint}");
            assert_ne!(without, threaded);
        }
    }

    #[test]
    fn gram_by_blocks_is_the_product() {
        let t = DMatrix::from_fn(30, 1000, |i, j| ((i * 7 + j * 3) as f64 * 0.01).sin() + 1e-3 * j as f64);
        let full = &t * t.transpose();
        for block in [1, 7, 999, 1000, 5000] {
            let g = gram_by_blocks(&t, block);
            assert!((&g - &full).amax() <= 1e-12 * full.amax(), "block {block}");
        }
    }

    #[test]
    fn grouped_trajectories_are_the_per_axis_ones_stacked() {
        let (seq, n, u, _) = cylinder(6, 8, 12);
        let per_axis = trajectories(seq.positions(), n, &u);
        for joint in [false, true] {
            let mut t = grouped_zeros(12, n, joint);
            // In two blocks of frames.
            trajectories_into(&mut t, &seq.positions()[..5 * n], 0, joint);
            trajectories_into(&mut t, &seq.positions()[5 * n..], 5, joint);
            rotate_trajectories(&mut t, &u, joint);
            // Each entry is the f64 rotation rounded once to f32.
            let f32s = |g: [DMatrix<f64>; 3]| g.map(|m| m.map(|x| x as f32));
            assert_eq!(t, f32s(groups(per_axis.clone(), joint)));
            let means = grouped_means(&t, joint);
            for (a, want) in per_axis.each_ref().map(mean_trajectory).iter().enumerate() {
                for (x, y) in means[a].iter().zip(want) {
                    assert!((x - y).abs() <= 1e-6 * y.abs().max(1.0), "axis {a}: {x} vs {y}");
                }
            }
            centre_in_place(&mut t, &means, joint);
            let want = groups(std::array::from_fn(|a| subtract_mean(&per_axis[a].map(|x| x as f32 as f64), &means[a])), joint);
            assert_eq!(t, f32s(want));
        }
        let mut sum = vec![[0.0; 3]; n];
        add_frames(&mut sum, &seq.positions()[..4 * n]);
        add_frames(&mut sum, &seq.positions()[4 * n..]);
        assert_eq!(rotation_of_sum(sum, 12), rotation(seq.positions(), n));
    }

    #[test]
    fn gram_schmidt() {
        let mut b = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, 0.0, 1.0, 0.0, 0.0]);
        orthonormalize(&mut b);
        assert!((b.column(0).dot(&b.column(1))).abs() < 1e-15);
        assert!((b.column(1).norm() - 1.0).abs() < 1e-15);
    }
}
