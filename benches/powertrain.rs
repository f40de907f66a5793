//! Powertrain throughput (docs/MODEL.md §3–§4): one vehicle step (action map, split,
//! dynamics, battery, cost) over slices of 4096 vehicles, per approach.
//! Reports elements (vehicle steps) per second.

use batchsim::config::{Approach, Phev};
use batchsim::vehicle::{PowerStep, Powertrain};
use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

const N: usize = 4096;

/// Deterministic spread of inputs: speeds in [0, 40) m/s, SOCs in [0, 1),
/// actions in [−1, 1) (a cheap LCG, no RNG dependency).
fn inputs(act_dim: usize) -> (Vec<f32>, Vec<f64>, Vec<f64>) {
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let actions = (0..N * act_dim)
        .map(|_| (2.0 * next() - 1.0) as f32)
        .collect();
    let v = (0..N).map(|_| 40.0 * next()).collect();
    let soc = (0..N).map(|_| next()).collect();
    (actions, v, soc)
}

fn bench_step(c: &mut Criterion) {
    let pt = Powertrain::new(&Phev::default(), 0.1).unwrap();
    let mut group = c.benchmark_group("powertrain_step");
    group.throughput(Throughput::Elements(N as u64));
    for approach in Approach::ALL {
        let (actions, v, soc) = inputs(approach.act_dim());
        let mut out = vec![PowerStep::default(); N];
        group.bench_with_input(
            BenchmarkId::new("step_batch", approach.name()),
            &approach,
            |b, &ap| {
                b.iter(|| {
                    pt.step_batch(
                        ap,
                        black_box(&actions),
                        black_box(&v),
                        black_box(&soc),
                        &mut out,
                    );
                    black_box(&out);
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
