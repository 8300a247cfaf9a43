//! The decode of whole `.dms` files in memory, all of it and by stage, best of 5 each:
//!
//! - `decode`: `dms_core::decode` (bytes in, every frame's positions out);
//! - `feed`: parsing and CSPECK, every chunk applied (`ProgressiveDecoder::of_file`), and of it
//!   the base layer alone (connectivity, attributes, building the spatial transform);
//! - `inverse`: the inverse spatial transform of every cluster (the first half of `frames()`);
//! - `synthesis`: `frames()` less `inverse` (the PCA products and the rotation);
//! - `speck`: the file's CSPECK streams decoded one after another on this thread from their
//!   exact integers coded again three ways: as raw bits (`partitioning`: the set partitioning
//!   alone), range-coded with the size-class contexts only (`entropy`: the difference) and as
//!   in the file, with the sibling contexts too (`siblings`: the difference again).
//!
//! `feed`, `inverse` and `synthesis` use every core the process may run on (`taskset -c 0` for
//! one); `speck` is one thread. Run by `scripts/decode-speed.sh`:
//!
//!     cargo run --release --example decode_stages -- FILE.dms...

use dms_core::speck::{encode_coded, BitCoder, Decoder};
use dms_core::{decode, Limits, ProgressiveDecoder};
use std::hint::black_box;
use std::time::Instant;

/// The fastest of five runs of `f`, in milliseconds (a setup `prep` before each, untimed).
fn best<S, T>(mut prep: impl FnMut() -> S, mut f: impl FnMut(S) -> T) -> f64 {
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let s = prep();
        let t = Instant::now();
        black_box(f(s));
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    best
}

/// The coefficients as far as a stream's complete planes give them: each estimate's bits from
/// its lowest complete plane up (an estimate is its interval's midpoint until the last plane).
fn known(d: &Decoder) -> Vec<i32> {
    let low = u32::from(d.nbp() - d.planes_decoded());
    let known = |e: f64| {
        let k = ((e.abs() as u64 >> low) << low) as i32;
        if e < 0.0 { -k } else { k }
    };
    d.estimates().iter().map(|&e| known(e)).collect()
}

fn main() {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        eprintln!("usage: decode_stages FILE.dms...");
        std::process::exit(2);
    }
    let limits = Limits::default();
    let threads = std::thread::available_parallelism().map_or(1, |t| t.get());
    for path in files {
        let bytes = std::fs::read(&path).unwrap_or_else(|e| {
            eprintln!("{path}: {e}");
            std::process::exit(1)
        });
        if let Err(e) = ProgressiveDecoder::of_file(&bytes, &limits) {
            eprintln!("{path}: {e}");
            std::process::exit(1);
        }
        let of_file = || ProgressiveDecoder::of_file(&bytes, &limits).expect("decoded once already");
        let total = best(|| (), |()| decode(&bytes, &limits).expect("decoded once already"));
        let feed = best(|| (), |()| of_file());
        // The base layer alone: connectivity, attributes, the spatial transform's structure.
        let base_len = of_file().info().map_or(0, |i| i.base_len as usize);
        let base = best(
            || (),
            |()| {
                let mut d = ProgressiveDecoder::new(limits);
                d.feed(0, &bytes[..base_len]).expect("a valid base layer");
                d
            },
        );
        let inverse = best(of_file, |d| d.inverse_transform_all());
        let frames = best(of_file, |mut d| d.frames().map(<[[f32; 3]]>::len));

        // The CSPECK streams again, from their integers as far as the file codes them (the
        // bits of the planes it holds; a plane a budget cut short is left out), coded again.
        let streams: Vec<(Vec<usize>, u8, u8, Vec<i32>)> = of_file()
            .speck_streams()
            .into_iter()
            .map(|(ch, dec)| (ch, dec.nbp(), dec.planes_decoded(), known(&dec)))
            .collect();
        let coded = |coder| -> Vec<(Vec<usize>, u8, Vec<Vec<u8>>)> {
            streams
                .iter()
                .map(|(ch, nbp, planes, ints)| {
                    let mut ps = encode_coded(ints, ch, *nbp, coder);
                    ps.truncate(usize::from(*planes));
                    (ch.clone(), *nbp, ps)
                })
                .collect()
        };
        let run = |planes: &[(Vec<usize>, u8, Vec<Vec<u8>>)], coder| {
            let mut sum = 0.0;
            for (ch, nbp, ps) in planes {
                let mut d = Decoder::with_coder(ch, *nbp, coder);
                for p in ps {
                    let _ = d.decode_plane(p);
                }
                sum += known(&d).iter().map(|&k| f64::from(k)).sum::<f64>();
            }
            sum
        };
        let check: f64 = streams.iter().map(|s| s.3.iter().map(|&k| f64::from(k)).sum::<f64>()).sum();
        let [raw, adaptive, siblings] = [BitCoder::Raw, BitCoder::Adaptive, BitCoder::Siblings].map(|coder| {
            let planes = coded(coder);
            assert_eq!(run(&planes, coder), check, "{path}: CSPECK coded again does not decode to the same integers");
            best(|| (), |()| run(&planes, coder))
        });
        // Each stream alone as in the file: the two threads of `feed` wait for the longer.
        let planes = coded(BitCoder::Siblings);
        let each: Vec<String> =
            planes.chunks(1).map(|one| format!("{:.1}", best(|| (), |()| run(one, BitCoder::Siblings)))).collect();
        let coefs: usize = streams.iter().map(|s| s.3.len()).sum();
        println!(
            "{path}: {threads} thread(s): decode {total:.1} ms = feed {feed:.1} (base layer {base:.1}) + inverse {inverse:.1} + synthesis {:.1}; \
             speck on one thread {siblings:.1} ms = partitioning {raw:.1} + entropy {:.1} + siblings {:.1} (streams {} ms, {coefs} coefficients)",
            frames - inverse,
            adaptive - raw,
            siblings - adaptive,
            each.join(" + "),
        );
    }
}
