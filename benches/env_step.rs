//! Batched environment throughput (issue 3): merge env-steps per second of
//! `BatchEnv::step` under the `constant:0` policy, all traffic included
//! (inter-episode buffers run inside the step), sweeping N ∈ {64, 256, 1024, 4096};
//! plus one traffic step of one road alone, and the bare IDM pass over one
//! lane of n vehicles (its cost per vehicle and its fixed cost per step bound
//! what the environment can reach: `docs/DESIGN.md`, "Where the environment's
//! time goes").

use batchsim::env::BatchEnv;
use batchsim::policy::{Baseline, BaselinePolicy, Policy};
use batchsim::rng::{SeedableRng, Xoshiro256PlusPlus};
use batchsim::traffic::kernel::{step_lane, LaneCols, W};
use batchsim::traffic::{Road, TrafficBlock};
use batchsim::vecenv::VecEnv;
use batchsim::Config;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn bench_env(c: &mut Criterion) {
    let cfg = Config::default();
    let mut g = c.benchmark_group("env_step");
    g.sample_size(20);
    for n in [64usize, 256, 1024, 4096] {
        let mut env = BatchEnv::new(&cfg, n, 0).unwrap();
        let mut pol = BaselinePolicy::new("constant:0", &cfg, 0).unwrap();
        let mut act = vec![0f32; n * env.act_dim()];
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                pol.act(env.observations(), &mut act);
                env.step_unchecked(&act);
            })
        });
    }
    g.finish();
    // 16 steps per iteration, counted as 16·n env-steps.
    let mut g = c.benchmark_group("env_rollout16");
    g.sample_size(10);
    let pt = batchsim::vehicle::Powertrain::from_config(&cfg).unwrap();
    let rp = Baseline::parse("constant:0", &cfg, 0)
        .unwrap()
        .row_wise()
        .unwrap();
    let policy = |obs: &[f32], out: &mut [f32]| rp.act_rows(&pt, cfg.run.approach, true, obs, out);
    for n in [64usize, 256, 1024, 4096] {
        let mut env = BatchEnv::new(&cfg, n, 0).unwrap();
        g.throughput(Throughput::Elements(16 * n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| env.rollout(16, &policy))
        });
    }
    g.finish();
}

fn bench_traffic(c: &mut Criterion) {
    let cfg = Config::default();
    let road = Road::new(&cfg).outside_step();
    let mut t = TrafficBlock::new(&road, 1);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
    for _ in 0..600 {
        t.step_env_random(&road, 0, &mut rng, None);
    }
    let mut g = c.benchmark_group("traffic");
    g.throughput(Throughput::Elements(1));
    g.bench_function("one_road_step", |b| {
        b.iter(|| t.step_env_random(&road, 0, &mut rng, None))
    });
    g.finish();
}

fn bench_lane(c: &mut Criterion) {
    let cfg = Config::default();
    let road = Road::new(&cfg).outside_step();
    let mut g = c.benchmark_group("lane_pass");
    for n in [2usize, 10, 18, 34, 66] {
        // n vehicles 40 m apart at 25 m/s behind a free leader, desired 27 m/s.
        let mut d: Vec<f64> = (0..n + W).map(|i| 500.0 - 40.0 * i as f64).collect();
        let mut v = vec![25.0; n + W];
        let mut a = vec![0.0; n + W];
        let v0 = vec![27.0; n + W];
        let iv: Vec<f64> = v0.iter().map(|x| 1.0 / x).collect();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, &n| {
            b.iter(|| {
                let cols = LaneCols {
                    d: &mut d,
                    v: &mut v,
                    a: &mut a,
                    v0: &v0,
                    inv_v0: &iv,
                };
                let j = &road.junction;
                step_lane(&road.idm, road.isa(), road.length, j, cols, n, &[], true);
                // Keep the positions in a fixed range (the gaps do not change).
                if d[0] > 1e5 {
                    d.iter_mut().for_each(|x| *x -= 1e5);
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_env, bench_traffic, bench_lane);
criterion_main!(benches);
