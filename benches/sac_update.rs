//! Criterion benchmarks of the SAC learner (docs/MODEL.md §7): one update at batch 256
//! (obs 12, act 2, hidden 64) on the fused and the candle path, batched
//! stochastic inference at 256 and 4096 observations, and replay sampling.
//! Throughput is reported in updates, observations and rows per second.

use batchsim::config::Config;
use batchsim::sac::{Backend, Learner, Replay, Sample};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn sample(n: usize) -> Sample {
    let mut s = Sample::zeros(n, 12, 2);
    for (i, v) in s.obs.iter_mut().chain(s.next_obs.iter_mut()).enumerate() {
        *v = ((i * 37 % 101) as f32 / 50.0) - 1.0;
    }
    for (i, v) in s.act.iter_mut().enumerate() {
        *v = ((i * 13 % 29) as f32 / 14.5) - 1.0;
    }
    s
}

fn update(c: &mut Criterion) {
    let mut g = c.benchmark_group("sac_update");
    g.throughput(Throughput::Elements(1));
    let s = sample(256);
    for (name, backend) in [("fused", Backend::Fused), ("candle", Backend::Candle)] {
        let mut l = Learner::new(&Config::default(), 12, 2, 0, backend).unwrap();
        g.bench_function(BenchmarkId::new(name, 256), |b| b.iter(|| l.update_on(&s)));
    }
    g.finish();
}

fn inference(c: &mut Criterion) {
    let mut g = c.benchmark_group("sac_inference");
    for n in [256usize, 4096] {
        g.throughput(Throughput::Elements(n as u64));
        let mut l = Learner::new(&Config::default(), 12, 2, 0, Backend::Fused).unwrap();
        let s = sample(n);
        let mut out = vec![0f32; n * 2];
        g.bench_function(BenchmarkId::new("fused", n), |b| {
            b.iter(|| l.act(&s.obs, n, false, &mut out))
        });
    }
    g.finish();
}

fn replay(c: &mut Criterion) {
    let mut g = c.benchmark_group("replay_sample");
    g.throughput(Throughput::Elements(256));
    let mut rb = Replay::new(12, 2, 100_000, 256, 0);
    let s = sample(1000);
    for _ in 0..100 {
        rb.push_batch(&s.obs, &s.act, &s.rew, &s.next_obs, &vec![0u8; 1000]);
    }
    g.bench_function("256_of_100k", |b| b.iter(|| rb.sample().idx[0]));
    g.finish();
}

criterion_group!(benches, update, inference, replay);
criterion_main!(benches);
