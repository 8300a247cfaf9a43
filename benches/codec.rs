//! Whole-codec benches: encode and full-quality decode (default settings: every bit plane), the
//! decode of a 1.21 bpfv file, and the decoder's two halves (feeding chunks = parsing + CSPECK;
//! `frames()` = inverse transform + trajectory PCA + rotation). Stage by stage against Draco:
//! `scripts/decode-speed.sh`.
//! Synthetic always; cow, samba and jump from ../shared/data when present.
//!
//! cargo bench --bench codec            (all)
//! cargo bench --bench codec -- samba   (one sequence)

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use dms_core::{decode, encode, io, synth, Budget, EncoderConfig, Limits, ProgressiveDecoder, Sequence, SgwtConfig, Transform};
use std::time::Duration;

fn modes() -> Vec<(&'static str, EncoderConfig)> {
    vec![
        ("lifting", EncoderConfig::default()),
        ("sgwt", EncoderConfig::default().with_transform(Transform::Sgwt(SgwtConfig::default()))),
    ]
}

fn bench_sequence(c: &mut Criterion, name: &str, seq: &Sequence, with_encode: bool) {
    let mut g = c.benchmark_group(name);
    g.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(4));
    for (mode, cfg) in modes() {
        if with_encode {
            g.bench_function(format!("encode/{mode}"), |b| b.iter(|| encode(seq, &cfg).unwrap()));
        }
        if with_encode && mode == "lifting" {
            // Under a budget the encoder designs a dozen candidates (`encode::search_levels`).
            let budget = cfg.clone().with_budget(Budget::Bpfv(1.21));
            g.bench_function("encode-1.21bpfv/lifting", |b| b.iter(|| encode(seq, &budget).unwrap()));
        }
        // Encoded the first time a bench that decodes it runs (a filtered run skips the rest).
        let full = std::cell::OnceCell::new();
        let bytes = || full.get_or_init(|| encode(seq, &cfg).unwrap()).as_slice();
        g.bench_function(format!("decode/{mode}"), |b| {
            let bytes = bytes();
            b.iter(|| decode(bytes, &Limits::default()).unwrap())
        });
        if mode == "lifting" {
            let small = std::cell::OnceCell::new();
            let cfg = cfg.clone().with_budget(Budget::Bpfv(1.21));
            g.bench_function("decode-1.21bpfv/lifting", |b| {
                let bytes = small.get_or_init(|| encode(seq, &cfg).unwrap());
                b.iter(|| decode(bytes, &Limits::default()).unwrap())
            });
        }
        g.bench_function(format!("decode-feed/{mode}"), |b| {
            let bytes = bytes();
            b.iter(|| {
                let mut d = ProgressiveDecoder::new(Limits::default());
                d.feed(0, bytes).unwrap();
                d
            })
        });
        g.bench_function(format!("decode-frames/{mode}"), |b| {
            let bytes = bytes();
            b.iter_batched(
                || {
                    let mut d = ProgressiveDecoder::new(Limits::default());
                    d.feed(0, bytes).unwrap();
                    d
                },
                |mut d| d.frames().map(<[[f32; 3]]>::len),
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

fn codec(c: &mut Criterion) {
    bench_sequence(c, "cylinder", &synth::twisting_cylinder(40, 30, 120), true);
    for name in ["cow", "samba", "jump"] {
        let Some(dir) = dms_e2e::real_sequence_dir(name) else { continue };
        let seq = io::read_input(dir.to_str().unwrap(), None).unwrap();
        bench_sequence(c, name, &seq, name == "cow");
    }
}

criterion_group!(benches, codec);
criterion_main!(benches);
