//! Quick timing of the fused SAC update at batch 256 (not a test):
//! `update_speed [threads] [bn]`, `bn` for input batch norm.
//! (That an update allocates nothing is checked by `tests/no_alloc.rs`.)
use batchsim_kernels::sac::{update, Batch, Dims, Hyper, State, Workspace};
use std::time::Instant;

fn main() {
    let d = Dims {
        obs: 12,
        act: 2,
        hidden: 64,
    };
    let mut s = State::zeros(d);
    for (i, v) in s.actor.iter_mut().chain(s.q.iter_mut()).enumerate() {
        *v = ((i * 37 % 101) as f32 / 500.0) - 0.1;
    }
    s.q_target.copy_from_slice(&s.q);
    let bn = std::env::args().nth(2).as_deref() == Some("bn");
    if bn {
        s = s.with_batch_norm();
    }
    let n = 256;
    let f = |len: usize| {
        (0..len)
            .map(|i| ((i * 13 % 29) as f32 / 14.5) - 1.0)
            .collect::<Vec<f32>>()
    };
    let (obs, act, rew, nobs, term, e1, e2) = (
        f(n * 12),
        f(n * 2),
        f(n),
        f(n * 12),
        vec![0f32; n],
        f(n * 2),
        f(n * 2),
    );
    let b = Batch {
        n,
        obs: &obs,
        act: &act,
        rew: &rew,
        next_obs: &nobs,
        term: &term,
        eps_next: &e1,
        eps: &e2,
    };
    let hy = Hyper {
        gamma: 0.99,
        tau: 0.005,
        lr: 3e-4,
        log_std_min: -5.0,
        log_std_max: 2.0,
        target_entropy: -2.0,
    };
    let mut ws = Workspace::new(d, n);
    ws.sync(&s);
    let threads: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(2);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        for _ in 0..50 {
            update(&mut s, &hy, &b, &mut ws);
        }
        // Blocks of 200 updates: the median and the fastest block (this
        // shared machine's timings drift by ±20 % between runs).
        let mut blocks: Vec<f64> = (0..15)
            .map(|_| {
                let t = Instant::now();
                for _ in 0..200 {
                    update(&mut s, &hy, &b, &mut ws);
                }
                t.elapsed().as_secs_f64() * 1e6 / 200.0
            })
            .collect();
        blocks.sort_by(f64::total_cmp);
        let (us, best) = (blocks[blocks.len() / 2], blocks[0]);
        let what = if bn { ", batch norm" } else { "" };
        println!("{threads} threads{what}: {us:.1} µs/update (median), {best:.1} (fastest)");
    });
}
