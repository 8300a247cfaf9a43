//! The mesh graph: its combinatorial Laplacian L = D - A, an upper bound on its spectrum, and a
//! locality-preserving vertex order. Encoder and decoder both build these from connectivity only,
//! so they agree exactly.
//!
//! Based on: D. K. Hammond, P. Vandergheynst, R. Gribonval, "Wavelets on graphs via spectral graph
//! theory", ACHA 30(2), 2011 (the seed paper's [33]): the SGWT is defined through the unnormalized
//! Laplacian of the graph (paper section "Spectral Wavelet Transform and CSPECK Encoding",
//! L = D - A before eq. 11), and its Chebyshev approximation needs an upper bound lambda_max on
//! the spectrum (Hammond sec. 6). The vertex order is Cuthill-McKee (E. Cuthill, J. McKee, 1969)
//! from a George-Liu pseudo-peripheral vertex (1979).
//!
//! Edges come from the triangle sides, with unit weights; duplicates, self-loops (degenerate
//! faces) and sides with an index `>= n` are dropped (validation of the faces happens earlier;
//! here they just must not panic).

/// L = D - A of a mesh's edge graph: the adjacency A as CSR (sorted `u32` column indices per
/// row, no diagonal) plus the degrees D. Weights are all 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Laplacian {
    /// Row `v` of A is `cols[offsets[v]..offsets[v + 1]]`.
    offsets: Vec<usize>,
    cols: Vec<u32>,
    /// `degree[v] == offsets[v + 1] - offsets[v]`, as f64 for the products.
    degree: Vec<f64>,
}

impl Laplacian {
    /// Builds L for `n` vertices from triangles. Never panics: out-of-range indices and
    /// degenerate sides are ignored, `n = 0` gives an empty graph.
    pub fn from_faces(n: usize, faces: &[[u32; 3]]) -> Laplacian {
        // Each undirected edge once as (min, max), in increasing order, which makes every CSR
        // row come out sorted: bucketed by min (a counting sort), each bucket (a vertex's few
        // larger neighbours) sorted and deduplicated. A sort of all 3T edges took a sixth of a
        // large mesh's base layer.
        let sides = || {
            faces
                .iter()
                .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
                .filter(|&(a, b)| a != b && (a as usize) < n && (b as usize) < n)
                .map(|(a, b)| (a.min(b) as usize, a.max(b)))
        };
        let mut start = vec![0usize; n + 1];
        for (lo, _) in sides() {
            start[lo + 1] += 1;
        }
        for v in 0..n {
            start[v + 1] += start[v];
        }
        let mut fill = start.clone();
        let mut larger = vec![0u32; start[n]];
        for (lo, hi) in sides() {
            larger[fill[lo]] = hi;
            fill[lo] += 1;
        }
        let mut edges: Vec<(usize, usize)> = Vec::with_capacity(start[n]);
        for v in 0..n {
            let bucket = &mut larger[start[v]..start[v + 1]];
            bucket.sort_unstable();
            let mut last = None;
            for &u in bucket.iter() {
                if last != Some(u) {
                    edges.push((v, u as usize));
                    last = Some(u);
                }
            }
        }
        let mut count = vec![0usize; n + 1];
        for &(a, b) in &edges {
            count[a] += 1;
            count[b] += 1;
        }
        let mut offsets = Vec::with_capacity(n + 1);
        let mut acc = 0usize;
        for &k in &count[..n] {
            offsets.push(acc);
            acc += k;
        }
        offsets.push(acc);
        let degree: Vec<f64> = count[..n].iter().map(|&k| k as f64).collect();
        // Fill: for row v, the entries u < v arrive (from edges (u, v)) before the entries
        // u > v (from edges (v, u)), each group in increasing u: rows end up sorted.
        let mut next = offsets[..n].to_vec();
        let mut cols = vec![0u32; acc];
        for &(a, b) in &edges {
            cols[next[a]] = b as u32;
            next[a] += 1;
            cols[next[b]] = a as u32;
            next[b] += 1;
        }
        debug_assert!((0..n).all(|v| cols[offsets[v]..offsets[v + 1]].windows(2).all(|w| w[0] < w[1])));
        Laplacian { offsets, cols, degree }
    }

    /// Number of vertices N.
    pub fn n(&self) -> usize {
        self.degree.len()
    }

    /// Number of undirected edges (the tests check the graph with it).
    #[cfg(test)]
    pub fn edge_count(&self) -> usize {
        self.cols.len() / 2
    }

    /// The neighbours of `v`, sorted. Panics if `v >= n`.
    pub fn neighbors(&self, v: usize) -> &[u32] {
        &self.cols[self.offsets[v]..self.offsets[v + 1]]
    }

    /// The degree of `v` (number of distinct neighbours). Panics if `v >= n`.
    pub fn degree(&self, v: usize) -> usize {
        self.offsets[v + 1] - self.offsets[v]
    }

    /// Largest degree (0 for an empty or edgeless graph); for [`gershgorin_bound`].
    #[cfg(test)]
    pub fn max_degree(&self) -> usize {
        (0..self.n()).map(|v| self.degree(v)).max().unwrap_or(0)
    }

    /// Y = L X for `c` signals stored vertex-major (`x[v * c + j]` is signal j at vertex v).
    /// The inner loops run over a contiguous c-long row, so they vectorize. Summation order is
    /// fixed (row order of A), so the result is deterministic.
    ///
    /// Panics if `x` or `y` is not `n * c` long.
    pub fn apply_block(&self, x: &[f64], y: &mut [f64], c: usize) {
        let n = self.n();
        assert!(x.len() == n * c && y.len() == n * c, "apply_block: expected {}x{c} blocks", n);
        if c == 0 {
            return;
        }
        if c == 1 {
            // One signal (Lanczos): no per-row slice set-up; same operation order as below,
            // so a signal gives bit-identical results whatever c is.
            for (v, yv) in y.iter_mut().enumerate() {
                *yv = self.neighbors(v).iter().fold(self.degree[v] * x[v], |acc, &u| acc - x[u as usize]);
            }
            return;
        }
        for (v, yr) in y.chunks_exact_mut(c).enumerate() {
            let d = self.degree[v];
            let xr = &x[v * c..(v + 1) * c];
            for (yj, &xj) in yr.iter_mut().zip(xr) {
                *yj = d * xj;
            }
            for &u in self.neighbors(v) {
                let xu = &x[u as usize * c..(u as usize + 1) * c];
                for (yj, &xj) in yr.iter_mut().zip(xu) {
                    *yj -= xj;
                }
            }
        }
    }

    /// `y = L x` for one signal.
    pub fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.apply_block(x, y, 1)
    }

    /// The degrees as f64 (the diagonal D).
    pub(crate) fn degrees_f64(&self) -> &[f64] {
        &self.degree
    }
}

/// Lanczos steps used by [`lambda_max_bound`]: the top of a mesh Laplacian's spectrum converges
/// to about 1e-3 relative in 30-40 steps, below the 1% margin.
const LANCZOS_STEPS: usize = 40;
/// Graphs this small get a dense eigendecomposition instead (exact, and cheaper than Lanczos).
const DENSE_MAX_N: usize = 64;

/// Gershgorin's bound on the spectrum of L = D - A: lambda_max <= 2 * max degree. Rigorous;
/// the tests compare `anderson_morley_bound` with it.
#[cfg(test)]
pub fn gershgorin_bound(l: &Laplacian) -> f64 {
    2.0 * l.max_degree() as f64
}

/// Anderson-Morley's bound lambda_max <= max over edges uv of (d_u + d_v): rigorous, never above
/// Gershgorin's, and noticeably tighter on meshes whose degrees vary.
fn anderson_morley_bound(l: &Laplacian) -> f64 {
    let mut best = 0usize;
    for v in 0..l.n() {
        for &u in l.neighbors(v) {
            best = best.max(l.degree(v) + l.degree(u as usize));
        }
    }
    best as f64
}

/// An upper bound on the largest eigenvalue of L, for the Chebyshev interval [0, lambda_max]
/// (Hammond et al. 2011, sec. 6: the polynomials diverge outside it, so it must not be an
/// underestimate). Deterministic.
///
/// Method: 40 Lanczos steps with full reorthogonalization from a fixed pseudo-random start,
/// bound = (largest Ritz value + its residual norm) * 1.01, clipped to the rigorous
/// Anderson-Morley bound. Graphs with at most 64 vertices use a dense eigendecomposition
/// (* 1.01). On Lanczos breakdown (an invariant Krylov subspace, e.g. many identical components)
/// the Anderson-Morley bound is returned. An edgeless graph (spectrum {0}) returns 1.0, so the
/// result is always positive and finite.
pub fn lambda_max_bound(l: &Laplacian) -> f64 {
    let n = l.n();
    let safe = anderson_morley_bound(l);
    if safe == 0.0 {
        return 1.0;
    }
    if n <= DENSE_MAX_N {
        return (dense_lambda_max(l) * 1.01).min(safe);
    }
    match lanczos_top(l, LANCZOS_STEPS) {
        Some((theta, resid)) => ((theta + resid) * 1.01).min(safe),
        None => safe,
    }
}

/// The largest eigenvalue of L by dense symmetric eigendecomposition (small graphs, tests).
pub(crate) fn dense_lambda_max(l: &Laplacian) -> f64 {
    dense_eigen(l).0.into_iter().fold(0.0, f64::max)
}

/// Eigenvalues of L, ascending, and the matching orthonormal eigenvectors as columns (dense;
/// for small graphs and tests).
pub(crate) fn dense_eigen(l: &Laplacian) -> (Vec<f64>, nalgebra::DMatrix<f64>) {
    let n = l.n();
    let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
    for v in 0..n {
        m[(v, v)] = l.degree(v) as f64;
        for &u in l.neighbors(v) {
            m[(v, u as usize)] = -1.0;
        }
    }
    let eig = nalgebra::SymmetricEigen::new(m);
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let vals = idx.iter().map(|&i| eig.eigenvalues[i]).collect();
    let vecs = nalgebra::DMatrix::from_fn(n, n, |r, k| eig.eigenvectors[(r, idx[k])]);
    (vals, vecs)
}

/// SplitMix64: a fixed, platform-independent pseudo-random sequence for start vectors.
pub(crate) fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `steps` Lanczos steps (full reorthogonalization, twice: classical Gram-Schmidt loses
/// orthogonality otherwise). Returns the largest Ritz value and its residual norm
/// |beta_m * s_m|, or None on breakdown.
fn lanczos_top(l: &Laplacian, steps: usize) -> Option<(f64, f64)> {
    let n = l.n();
    let m = steps.min(n);
    let mut seed = 0x5347_5754_u64; // "SGWT"
    let mut q: Vec<f64> = (0..n).map(|_| (splitmix64(&mut seed) >> 11) as f64 / (1u64 << 53) as f64 - 0.5).collect();
    let nrm = dot(&q, &q).sqrt();
    q.iter_mut().for_each(|x| *x /= nrm);
    let mut basis: Vec<Vec<f64>> = Vec::with_capacity(m);
    let (mut alpha, mut beta) = (Vec::with_capacity(m), Vec::with_capacity(m));
    let mut w = vec![0.0; n];
    let scale = anderson_morley_bound(l).max(1.0);
    for _ in 0..m {
        l.apply(&q, &mut w);
        let a = dot(&w, &q);
        basis.push(std::mem::take(&mut q));
        for _pass in 0..2 {
            for b in &basis {
                let h = dot(&w, b);
                w.iter_mut().zip(b).for_each(|(wi, bi)| *wi -= h * bi);
            }
        }
        alpha.push(a);
        let b = dot(&w, &w).sqrt();
        beta.push(b);
        if b <= 1e-10 * scale {
            // Invariant subspace: Ritz values are eigenvalues, but possibly not the top one
            // (start vector orthogonal to it). Let the caller use the rigorous bound.
            return None;
        }
        q = w.iter().map(|x| x / b).collect();
    }
    let k = alpha.len();
    let mut t = nalgebra::DMatrix::<f64>::zeros(k, k);
    for i in 0..k {
        t[(i, i)] = alpha[i];
        if i + 1 < k {
            t[(i, i + 1)] = beta[i];
            t[(i + 1, i)] = beta[i];
        }
    }
    let eig = nalgebra::SymmetricEigen::new(t);
    let (imax, &theta) = eig.eigenvalues.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let resid = (beta[k - 1] * eig.eigenvectors[(k - 1, imax)]).abs();
    (theta.is_finite() && resid.is_finite()).then_some((theta, resid))
}

/// [`cuthill_mckee`] of the mesh's graph (tests; the transform builds the graph once for both).
#[cfg(test)]
pub fn locality_order(n: usize, faces: &[[u32; 3]]) -> Vec<u32> {
    cuthill_mckee(&Laplacian::from_faces(n, faces))
}

/// A deterministic locality-preserving vertex order of the graph `l` from connectivity only
/// (it costs no bits): Cuthill-McKee per connected component, each started from a George-Liu
/// pseudo-peripheral vertex, neighbours visited by increasing degree then index. Components
/// come in order of their smallest vertex index; vertices without edges (isolated,
/// unreferenced) come last, in index order. The result is a permutation of `0..n` (`order[i]`
/// = the i-th vertex).
pub fn cuthill_mckee(l: &Laplacian) -> Vec<u32> {
    let n = l.n();
    let mut order = Vec::with_capacity(n);
    let mut placed = vec![false; n];
    let mut level = vec![u32::MAX; n];
    let mut nbrs: Vec<u32> = Vec::new();
    for start in 0..n {
        if placed[start] || l.degree(start) == 0 {
            continue;
        }
        let root = pseudo_peripheral(l, start, &mut level);
        let first = order.len();
        order.push(root as u32);
        placed[root] = true;
        let mut head = first;
        while head < order.len() {
            let v = order[head] as usize;
            head += 1;
            nbrs.clear();
            nbrs.extend(l.neighbors(v).iter().copied().filter(|&u| !placed[u as usize]));
            nbrs.sort_by_key(|&u| (l.degree(u as usize), u));
            for &u in &nbrs {
                placed[u as usize] = true;
                order.push(u);
            }
        }
    }
    order.extend((0..n).filter(|&v| l.degree(v) == 0).map(|v| v as u32));
    debug_assert_eq!(order.len(), n);
    order
}

/// BFS from `root` over its component: (vertices in BFS order, eccentricity). `level` is
/// scratch (all u32::MAX on entry and exit).
fn bfs_levels(l: &Laplacian, root: usize, level: &mut [u32]) -> (Vec<u32>, u32) {
    let mut queue = vec![root as u32];
    level[root] = 0;
    let mut head = 0;
    while head < queue.len() {
        let v = queue[head] as usize;
        head += 1;
        for &u in l.neighbors(v) {
            if level[u as usize] == u32::MAX {
                level[u as usize] = level[v] + 1;
                queue.push(u);
            }
        }
    }
    let ecc = queue.last().map_or(0, |&v| level[v as usize]);
    (queue, ecc)
}

/// George-Liu: from `start`, repeatedly jump to a minimum-degree vertex of the last BFS level
/// (ties: smallest index) while the eccentricity grows. A handful of BFS passes at most.
fn pseudo_peripheral(l: &Laplacian, start: usize, level: &mut [u32]) -> usize {
    let mut root = start;
    let (mut queue, mut ecc) = bfs_levels(l, root, level);
    for _ in 0..16 {
        let cand = queue
            .iter()
            .filter(|&&v| level[v as usize] == ecc)
            .min_by_key(|&&v| (l.degree(v as usize), v))
            .map_or(root, |&v| v as usize);
        for &v in &queue {
            level[v as usize] = u32::MAX;
        }
        let (q2, e2) = bfs_levels(l, cand, level);
        if e2 <= ecc {
            for &v in &q2 {
                level[v as usize] = u32::MAX;
            }
            return root;
        }
        root = cand;
        queue = q2;
        ecc = e2;
    }
    for &v in &queue {
        level[v as usize] = u32::MAX;
    }
    root
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
pub(crate) mod tests {
    use super::*;

    /// A w x h grid of vertices, two triangles per cell (the same split as synth::waving_grid).
    pub(crate) fn grid_faces(w: usize, h: usize) -> Vec<[u32; 3]> {
        let mut f = Vec::new();
        for j in 0..h - 1 {
            for i in 0..w - 1 {
                let a = (j * w + i) as u32;
                let (b, c) = (a + 1, a + w as u32);
                f.push([a, b, c + 1]);
                f.push([a, c + 1, c]);
            }
        }
        f
    }

    /// Two grids side by side (vertex indices interleaved by offset) plus isolated vertices.
    pub(crate) fn two_components() -> (usize, Vec<[u32; 3]>) {
        let mut f = grid_faces(4, 3);
        let off = 12u32;
        f.extend(grid_faces(3, 3).iter().map(|t| [t[0] + off, t[1] + off, t[2] + off]));
        (12 + 9 + 2, f) // vertices 21, 22 isolated
    }

    fn dense(l: &Laplacian) -> Vec<Vec<f64>> {
        let n = l.n();
        let mut m = vec![vec![0.0; n]; n];
        for v in 0..n {
            let mut e = vec![0.0; n];
            e[v] = 1.0;
            l.apply(&e, &mut m[v]); // column v = row v (symmetric checked below)
        }
        m
    }

    #[test]
    fn laplacian_structure() {
        let faces = grid_faces(6, 7);
        let l = Laplacian::from_faces(42, &faces);
        assert_eq!(l.n(), 42);
        // 6x7 grid: 5*7 + 6*6 axis edges + 5*6 diagonals.
        assert_eq!(l.edge_count(), 35 + 36 + 30);
        let m = dense(&l);
        for v in 0..42 {
            let s: f64 = m[v].iter().sum();
            assert_eq!(s, 0.0, "row {v} sums to {s}");
            for u in 0..42 {
                assert_eq!(m[v][u], m[u][v]);
            }
            assert_eq!(m[v][v], l.degree(v) as f64);
        }
        // Corner 0 touches 1, 6 and (diagonal) 7; an interior vertex has degree 6.
        assert_eq!(l.neighbors(0), &[1, 6, 7]);
        assert_eq!(l.degree(6 + 2), 6);
        assert_eq!(l.max_degree(), 6);
    }

    #[test]
    fn duplicates_degenerate_and_out_of_range_dropped() {
        let faces = [[0, 1, 2], [2, 1, 0], [0, 0, 1], [1, 2, 9], [3, 3, 3]];
        let l = Laplacian::from_faces(4, &faces);
        assert_eq!(l.edge_count(), 3);
        assert_eq!(l.degree(3), 0);
        assert_eq!(l.neighbors(1), &[0, 2]);
    }

    #[test]
    fn degenerate_graphs_do_not_panic() {
        for (n, faces) in [(0usize, vec![]), (1, vec![]), (1, vec![[0u32, 0, 0]]), (5, vec![]), (3, vec![[0, 1, 2]])] {
            let l = Laplacian::from_faces(n, &faces);
            let b = lambda_max_bound(&l);
            assert!(b.is_finite() && b > 0.0);
            let mut y = vec![0.0; n * 2];
            l.apply_block(&vec![1.0; n * 2], &mut y, 2);
            assert!(y.iter().all(|&v| v == 0.0));
            let o = locality_order(n, &faces);
            let mut s = o.clone();
            s.sort_unstable();
            assert_eq!(s, (0..n as u32).collect::<Vec<_>>());
        }
    }

    #[test]
    fn apply_block_matches_columns() {
        let faces = grid_faces(9, 5);
        let l = Laplacian::from_faces(45, &faces);
        let c = 5;
        let mut seed = 7;
        let x: Vec<f64> = (0..45 * c).map(|_| (splitmix64(&mut seed) % 1000) as f64 / 7.0).collect();
        let mut y = vec![0.0; 45 * c];
        l.apply_block(&x, &mut y, c);
        for j in 0..c {
            let xj: Vec<f64> = (0..45).map(|v| x[v * c + j]).collect();
            let mut yj = vec![0.0; 45];
            l.apply(&xj, &mut yj);
            for v in 0..45 {
                assert_eq!(yj[v], y[v * c + j]);
            }
        }
    }

    #[test]
    fn lambda_max_bound_is_safe_and_tight() {
        // Lanczos path needs n > 64: grids of 9x8 .. 30x30, a cylinder-like strip, 2 components.
        let mut cases: Vec<(usize, Vec<[u32; 3]>)> = Vec::new();
        for (w, h) in [(9, 8), (12, 11), (20, 17), (30, 30)] {
            cases.push((w * h, grid_faces(w, h)));
        }
        let mut f = grid_faces(10, 8);
        f.extend(grid_faces(9, 9).iter().map(|t| [t[0] + 80, t[1] + 80, t[2] + 80]));
        cases.push((80 + 81 + 3, f));
        cases.push(two_components());
        for (n, faces) in cases {
            let l = Laplacian::from_faces(n, &faces);
            let exact = dense_lambda_max(&l);
            let b = lambda_max_bound(&l);
            let g = gershgorin_bound(&l);
            eprintln!("n={n}: lambda_max {exact:.6}, bound {b:.6} ({:+.2}%), Gershgorin {g}", 100.0 * (b / exact - 1.0));
            assert!(b >= exact, "n={n}: bound {b} < lambda_max {exact}");
            assert!(b <= exact * 1.03, "n={n}: bound {b} loose vs {exact} (Gershgorin {g})");
            assert!(b <= g);
            if n > DENSE_MAX_N {
                let (theta, resid) = lanczos_top(&l, LANCZOS_STEPS).expect("no breakdown");
                assert!(theta <= exact + 1e-9 && theta + resid >= exact - 1e-9);
            }
        }
    }

    #[test]
    fn locality_order_is_deterministic_permutation() {
        let (n, faces) = two_components();
        let o = locality_order(n, &faces);
        let mut s = o.clone();
        s.sort_unstable();
        assert_eq!(s, (0..n as u32).collect::<Vec<_>>());
        assert_eq!(o, locality_order(n, &faces));
        // Components are contiguous in the order, isolated vertices last.
        assert!(o[..12].iter().all(|&v| v < 12));
        assert!(o[12..21].iter().all(|&v| (12..21).contains(&v)));
        assert_eq!(&o[21..], &[21, 22]);
        // Locality: on a 30x30 grid, consecutive vertices are close (bandwidth of the order).
        let faces = grid_faces(30, 30);
        let o = locality_order(900, &faces);
        let mut pos = vec![0usize; 900];
        for (i, &v) in o.iter().enumerate() {
            pos[v as usize] = i;
        }
        let l = Laplacian::from_faces(900, &faces);
        let bw = (0..900).flat_map(|v| l.neighbors(v).iter().map(move |&u| (v, u as usize)))
            .map(|(v, u)| pos[v].abs_diff(pos[u])).max().unwrap_or(0);
        eprintln!("30x30 grid: bandwidth of the locality order {bw}");
        assert!(bw <= 62, "bandwidth {bw}");
    }
}
