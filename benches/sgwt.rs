//! Graph and SGWT stages on synthetic meshes (twisting cylinders, N ~ 3000 and ~ 10000):
//! Laplacian block mat-vec (ours vs sprs's CSR x dense), lambda_max, SGWT forward and inverse
//! with c = 3 * 32 signals (3 axes x 32 PCA coefficients of a cluster), and c = 3 * 48 at
//! N = 2904 (the cow's size).
//!
//!     cargo bench --bench sgwt [-- FILTER]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use dms_core::graph::{lambda_max_bound, Laplacian};
use dms_core::sgwt::{Sgwt, SgwtParams};
use dms_core::synth::twisting_cylinder;
use std::hint::black_box;
use std::time::Duration;

/// (label, rings, segments): N = rings * segments.
const MESHES: [(&str, usize, usize); 3] = [("N3000", 50, 60), ("N2904", 44, 66), ("N10000", 100, 100)];

fn mesh(rings: usize, segments: usize) -> Laplacian {
    let seq = twisting_cylinder(rings, segments, 2);
    Laplacian::from_faces(seq.vertex_count(), seq.faces())
}

fn signals(n: usize, c: usize) -> Vec<f64> {
    let mut rng = dms_e2e::Rng(0x1234_5678);
    (0..n * c).map(|_| rng.unit() - 0.5).collect()
}

fn sprs_laplacian(l: &Laplacian) -> sprs::CsMat<f64> {
    let n = l.n();
    let (mut indptr, mut indices, mut data) = (vec![0usize], Vec::new(), Vec::new());
    for v in 0..n {
        let mut row: Vec<(usize, f64)> = l.neighbors(v).iter().map(|&u| (u as usize, -1.0)).collect();
        row.push((v, l.degree(v) as f64));
        row.sort_by_key(|e| e.0);
        for (u, w) in row {
            indices.push(u);
            data.push(w);
        }
        indptr.push(indices.len());
    }
    sprs::CsMat::new((n, n), indptr, indices, data)
}

fn matvec(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("matvec");
    g.sample_size(20).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_millis(500));
    for (label, r, s) in MESHES {
        let l = mesh(r, s);
        let n = l.n();
        for c in [1usize, 96] {
            let x = signals(n, c);
            let mut y = vec![0.0; n * c];
            g.throughput(Throughput::Elements((n * c) as u64));
            g.bench_function(BenchmarkId::new(format!("dms_apply_block/{label}"), c), |b| {
                b.iter(|| l.apply_block(black_box(&x), &mut y, c))
            });
            let sm = sprs_laplacian(&l);
            let xa = ndarray::Array2::from_shape_vec((n, c), x.clone()).expect("shape");
            let mut ya = ndarray::Array2::<f64>::zeros((n, c));
            g.bench_function(BenchmarkId::new(format!("sprs_mulacc/{label}"), c), |b| {
                b.iter(|| {
                    ya.fill(0.0);
                    sprs::prod::csr_mulacc_dense_rowmaj(sm.view(), black_box(xa.view()), ya.view_mut());
                })
            });
            g.bench_function(BenchmarkId::new(format!("sprs_mul_op/{label}"), c), |b| {
                b.iter(|| black_box(&sm * &xa))
            });
            // Same result?
            l.apply_block(&x, &mut y, c);
            let yb = &sm * &xa;
            let err = y.iter().zip(yb.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
            assert!(err < 1e-12, "sprs disagrees: {err}");
        }
    }
    g.finish();
}

fn lambda_max(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("lambda_max");
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    for (label, r, s) in MESHES {
        let l = mesh(r, s);
        g.bench_function(label, |b| b.iter(|| lambda_max_bound(black_box(&l))));
    }
    g.finish();
}

fn transform(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("sgwt");
    g.sample_size(10).measurement_time(Duration::from_secs(5)).warm_up_time(Duration::from_millis(500));
    for (label, r, s) in MESHES {
        let l = mesh(r, s);
        let n = l.n();
        let t = Sgwt::new(lambda_max_bound(&l), &SgwtParams::default()).expect("design");
        let c = if label == "N2904" { 3 * 48 } else { 3 * 32 };
        let x = signals(n, c);
        let bands = t.forward(&l, &x, c);
        let refs: Vec<Option<&[f64]>> = bands.iter().map(|b| Some(b.as_slice())).collect();
        g.throughput(Throughput::Elements((n * c) as u64));
        g.bench_function(BenchmarkId::new(format!("forward/{label}"), c), |b| {
            b.iter(|| black_box(t.forward(&l, black_box(&x), c)))
        });
        g.bench_function(BenchmarkId::new(format!("inverse/{label}"), c), |b| {
            b.iter(|| black_box(t.inverse(&l, black_box(&refs), c)))
        });
        if label == "N3000" {
            g.bench_function(BenchmarkId::new(format!("design/{label}"), c), |b| {
                b.iter(|| Sgwt::new(black_box(t.lambda_max()), &SgwtParams::default()))
            });
        }
    }
    g.finish();
}

criterion_group!(benches, matvec, lambda_max, transform);
criterion_main!(benches);
