//! CSPECK throughput: encode and decode (all planes, then reconstruct) of ~1M and ~1.5M
//! coefficients in 150 channels with decaying magnitudes (spectral-like: Laplacian noise under
//! an envelope falling along each channel and from channel to channel).
//!
//! Raw bits for both sizes, and the adaptive range coders (`BitCoder::Adaptive`, `BitCoder::Siblings`:
//! the one files use) for 1M.
//!
//! `cargo bench --bench speck`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use dms_core::speck::{encode, encode_coded, plane_count, BitCoder, Decoder};
use std::hint::black_box;

/// `total` coefficients in `channels` channels of varying length; channel `c` has peak
/// amplitude 1000 exp(-c/40) and envelope exp(-8 i / len) along it.
fn decaying_channels(total: usize, channels: usize) -> (Vec<i32>, Vec<usize>) {
    let mut rng = dms_e2e::Rng(0x2545_f491_4f6c_dd1d);
    let mut next = move || rng.next_u64();
    let mut lens = Vec::with_capacity(channels);
    let mut left = total;
    for c in 0..channels {
        let len = if c + 1 == channels { left } else { (total / channels / 2 + (next() as usize) % (total / channels)).min(left) };
        lens.push(len);
        left -= len;
    }
    let mut coefs = Vec::with_capacity(total);
    for (c, &len) in lens.iter().enumerate() {
        let peak = 1000.0 * (-(c as f64) / 40.0).exp();
        for i in 0..len {
            let u = ((next() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
            let mag = -u.ln() * peak * (-8.0 * i as f64 / len as f64).exp();
            let k = mag.round() as i32;
            coefs.push(if next() & 1 == 0 { k } else { -k });
        }
    }
    (coefs, lens)
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("speck");
    g.sample_size(10);
    for total in [1_000_000usize, 1_500_000] {
        let (coefs, lens) = decaying_channels(total, 150);
        let nbp = plane_count(&coefs);
        let planes = encode(&coefs, &lens, nbp);
        let bytes: usize = planes.iter().map(Vec::len).sum();
        eprintln!("speck bench: {total} coefficients, {nbp} planes, {:.3} bits/coef", bytes as f64 * 8.0 / total as f64);
        g.throughput(Throughput::Elements(total as u64));
        g.bench_with_input(BenchmarkId::new("encode", total), &total, |b, _| {
            b.iter(|| encode(black_box(&coefs), &lens, nbp))
        });
        let mut out = vec![0.0; total];
        g.bench_with_input(BenchmarkId::new("decode", total), &total, |b, _| {
            b.iter(|| {
                let mut d = Decoder::new(&lens, nbp);
                for p in &planes {
                    let _ = d.decode_plane(black_box(p));
                }
                out.copy_from_slice(d.estimates());
            })
        });
        if total == 1_000_000 {
            // The adaptive coders: Siblings is what files use (speck-adaptive).
            for (name, coder) in [("adaptive", BitCoder::Adaptive), ("siblings", BitCoder::Siblings)] {
                let planes = encode_coded(&coefs, &lens, nbp, coder);
                let bytes: usize = planes.iter().map(Vec::len).sum();
                eprintln!("speck bench: {name} {:.3} bits/coef", bytes as f64 * 8.0 / total as f64);
                g.bench_with_input(BenchmarkId::new(format!("encode_{name}"), total), &total, |b, _| {
                    b.iter(|| encode_coded(black_box(&coefs), &lens, nbp, coder))
                });
                g.bench_with_input(BenchmarkId::new(format!("decode_{name}"), total), &total, |b, _| {
                    b.iter(|| {
                        let mut d = Decoder::with_coder(&lens, nbp, coder);
                        for p in &planes {
                            let _ = d.decode_plane(black_box(p));
                        }
                        out.copy_from_slice(d.estimates());
                    })
                });
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
