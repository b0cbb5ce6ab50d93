//! The loop's own bookkeeping per wake (`cargo bench --bench rt_stats`):
//! recording a wake into the HDR histogram, and what the loop spends once
//! per second computing and publishing a snapshot (the figures quoted in
//! src/rt/stats.rs).

use criterion::{Criterion, criterion_group, criterion_main};
use epb_estimator::rt::{LatencyStats, SharedStats, Wake};
use std::hint::black_box;

fn bench_stats(c: &mut Criterion) {
    let mut group = c.benchmark_group("rt_stats");
    let mut stats = LatencyStats::new();
    let mut k = 0u64;
    group.bench_function("record", |b| {
        b.iter(|| {
            k = k.wrapping_add(7919);
            stats.record(black_box(&Wake { first_index: 0, due: 1, latency_ns: 10_000 + k % 90_000 }));
        })
    });

    // A day-like distribution: mostly 10–100 µs, a tail to 2 ms.
    let mut populated = LatencyStats::new();
    for i in 0..1_000_000u64 {
        let ns = if i % 1000 == 0 { 100_000 + (i % 1_900_000) } else { 10_000 + (i * 7919) % 90_000 };
        populated.record(&Wake { first_index: 0, due: 1, latency_ns: ns });
    }
    group.bench_function("snapshot", |b| b.iter(|| black_box(populated.snapshot())));

    let shared = SharedStats::new();
    let snap = populated.snapshot();
    group.bench_function("publish", |b| b.iter(|| shared.publish(black_box(&snap))));
    group.bench_function("read", |b| b.iter(|| black_box(shared.snapshot())));
    group.finish();
}

criterion_group!(benches, bench_stats);
criterion_main!(benches);
