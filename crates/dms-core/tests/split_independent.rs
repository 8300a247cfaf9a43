//! The progressive decoder gives the same result however the bytes arrive (image-png's
//! buf_independent): all at once, in order by chunk, in reverse, shuffled, byte by byte, in
//! overlapping ranges; a corrupted chunk is rejected and can be fed again.

use dms_core::synth::twisting_cylinder;
use dms_core::{encode, ChunkProblem, Clusters, EncoderConfig, Event, Limits, ProgressiveDecoder, Want};

fn sample() -> Vec<u8> {
    let s = twisting_cylinder(12, 10, 36);
    encode(&s, &EncoderConfig::default().with_clusters(Clusters::Fixed(3)).with_min_cluster_len(8)).unwrap()
}

fn frames(d: &mut ProgressiveDecoder) -> Vec<[f32; 3]> {
    d.frames().expect("base layer").to_vec()
}

fn ranges(bytes: &[u8]) -> Vec<std::ops::Range<u64>> {
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, bytes).unwrap();
    let info = d.info().unwrap();
    std::iter::once(0..info.base_len).chain(info.chunks.iter().map(|c| c.offset..c.offset + c.len as u64)).collect()
}

fn feed_ranges(bytes: &[u8], order: &[std::ops::Range<u64>]) -> ProgressiveDecoder {
    let mut d = ProgressiveDecoder::new(Limits::default());
    for r in order {
        d.feed(r.start, &bytes[r.start as usize..r.end as usize]).unwrap();
    }
    d
}

#[test]
fn same_output_whatever_the_arrival_order() {
    let bytes = sample();
    let mut whole = ProgressiveDecoder::new(Limits::default());
    whole.feed(0, &bytes).unwrap();
    assert!(whole.is_complete());
    let want = frames(&mut whole);
    let r = ranges(&bytes);

    let mut in_order = feed_ranges(&bytes, &r);
    assert_eq!(frames(&mut in_order), want);

    // Chunks in reverse after the base layer: held until their predecessors arrive.
    let mut rev = vec![r[0].clone()];
    rev.extend(r[1..].iter().rev().cloned());
    let mut reversed = feed_ranges(&bytes, &rev);
    assert!(reversed.is_complete());
    assert_eq!(frames(&mut reversed), want);

    // Chunks before the base layer, shuffled deterministically.
    let mut shuffled: Vec<_> = r.to_vec();
    dms_e2e::Rng(12345).shuffle(&mut shuffled);
    let mut sh = feed_ranges(&bytes, &shuffled);
    assert_eq!(frames(&mut sh), want);

    // Byte by byte.
    let mut d = ProgressiveDecoder::new(Limits::default());
    for (i, b) in bytes.iter().enumerate() {
        d.feed(i as u64, std::slice::from_ref(b)).unwrap();
    }
    assert!(d.is_complete());
    assert_eq!(frames(&mut d), want);

    // Overlapping, odd-sized ranges (and some past the end, which are ignored).
    let mut d = ProgressiveDecoder::new(Limits::default());
    let mut at = 0usize;
    while at < bytes.len() {
        let end = (at + 777).min(bytes.len() + 10);
        d.feed(at as u64, &[&bytes[at..end.min(bytes.len())], &[0u8; 10][..end.saturating_sub(bytes.len())]].concat()).unwrap();
        at += 500;
    }
    assert_eq!(frames(&mut d), want);
}

#[test]
fn wanted_ranges_follow_goals() {
    let bytes = sample();
    let mut d = ProgressiveDecoder::new(Limits::default());
    assert_eq!(d.next_wanted(), Some(0..32));
    d.feed(0, &bytes[..32]).unwrap();
    let base = d.next_wanted().unwrap();
    assert_eq!(base.start, 32);
    d.feed(base.start, &bytes[base.start as usize..base.end as usize]).unwrap();
    let info = d.info().unwrap().clone();
    // Whole file: one coalesced range.
    assert_eq!(d.wanted(Want::All), vec![info.base_len..info.file_len]);
    // A byte budget: the file-order prefix that fits.
    let budget = info.base_len + (info.file_len - info.base_len) / 2;
    let w = d.wanted(Want::Bytes(budget));
    assert_eq!(w.len(), 1);
    assert!(w[0].end <= budget && w[0].start == info.base_len);
    // A quality target: up to the first chunk the index says reaches it.
    let target = info.chunks[info.chunks.len() / 2].kg_after as f64;
    let w = d.wanted(Want::Kg(target));
    let last = info.chunks.iter().position(|c| c.kg_after as f64 <= target).unwrap();
    assert_eq!(w, vec![info.base_len..info.chunks[last].offset + info.chunks[last].len as u64]);
    // Levels: only chunks below the level.
    for r in d.wanted(Want::Levels(2)) {
        assert!(info.chunks.iter().filter(|c| c.offset >= r.start && c.offset < r.end).all(|c| c.level < 2));
    }
}

#[test]
fn corrupted_chunk_is_rejected_then_accepted_when_refetched() {
    let bytes = sample();
    let r = ranges(&bytes);
    let mut d = ProgressiveDecoder::new(Limits::default());
    d.feed(0, &bytes[..r[0].end as usize]).unwrap();
    let c = r[3].clone();
    let mut bad = bytes[c.start as usize..c.end as usize].to_vec();
    bad[0] ^= 0x40;
    let ev = d.feed(c.start, &bad).unwrap();
    assert!(ev.iter().any(|e| matches!(e, Event::ChunkRejected { reason: ChunkProblem::Checksum, .. })), "{ev:?}");
    assert!(d.wanted(Want::All).iter().any(|w| w.start <= c.start && w.end >= c.end));
    d.feed(c.start, &bytes[c.start as usize..c.end as usize]).unwrap();
    for w in r.iter().skip(1) {
        d.feed(w.start, &bytes[w.start as usize..w.end as usize]).unwrap();
    }
    assert!(d.is_complete());
    let mut whole = ProgressiveDecoder::new(Limits::default());
    whole.feed(0, &bytes).unwrap();
    assert_eq!(frames(&mut d), frames(&mut whole));
}
