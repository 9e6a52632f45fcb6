//! Decoding one sample burst, and parsing its response frame.
use std::hint::black_box;

use bno055::protocol::{Response, encode_data_response, parse_response};
use bno055::sample::{BURST_LEN, Sample};
use criterion::{Criterion, criterion_group, criterion_main};

fn burst() -> [u8; BURST_LEN] {
    std::array::from_fn(|i| (i as u8).wrapping_mul(37))
}

fn bench(c: &mut Criterion) {
    let data = burst();
    let mut frame = Vec::new();
    encode_data_response(&data, &mut frame).expect("frame");
    c.bench_function("decode_sample_burst", |b| {
        b.iter(|| Sample::decode(black_box(&data), black_box(1)))
    });
    c.bench_function("parse_and_decode_burst_frame", |b| {
        b.iter(|| match parse_response(black_box(&frame)) {
            Ok((Response::Data(d), _)) => <&[u8; BURST_LEN]>::try_from(d).ok().map(|b| Sample::decode(b, 1)),
            _ => None,
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
