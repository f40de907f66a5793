//! Trainer tests on the toy point-mass environment: learning, bit-identical
//! checkpoints for 1 and 2 rayon threads (with and without batch norm),
//! resume and failure handling.

use super::toy_env::ToyEnv;
use super::trainer::{train, TrainOptions, CHECKPOINT};
use crate::config::Config;
use crate::vecenv::{EpisodeLog, VecEnv};
use std::path::PathBuf;

fn toy_cfg(learning_starts: usize, batch: usize) -> Config {
    let mut c = Config::default();
    c.run.seed = 7;
    c.sac.learning_starts = learning_starts;
    c.sac.batch_size = batch;
    c.sac.buffer_size = 50_000;
    c
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("batchsim-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts(dir: &PathBuf, steps: u64) -> TrainOptions {
    TrainOptions {
        quiet: true,
        steps: Some(steps),
        log_every: 500,
        checkpoint_every: 1000,
        ..TrainOptions::new(dir)
    }
}

/// Mean return of uniform-random actions on the toy env.
fn random_return() -> f64 {
    let mut env = ToyEnv::new(8, 99);
    let mut g = crate::rng::purpose_stream(1, 2);
    let (mut logs, mut act) = (Vec::<EpisodeLog>::new(), vec![0f32; 8]);
    while logs.len() < 200 {
        act.iter_mut()
            .for_each(|a| *a = crate::rng::uniform_in(&mut g, -1.0, 1.0) as f32);
        env.step(&act);
        env.drain_episodes(&mut logs);
    }
    logs.iter().map(|l| l.ret).sum::<f64>() / logs.len() as f64
}

#[test]
fn sac_learns_the_toy_env() {
    let dir = tmp("learn");
    let mut cfg = toy_cfg(1000, 64);
    cfg.sac.lr = 1e-3;
    cfg.sac.updates_per_step = 0.5;
    let mut env = ToyEnv::new(4, 3);
    let rep = train(&mut env, &cfg, &opts(&dir, 14_000)).unwrap();
    let base = random_return();
    assert!(rep.updates >= 6000, "{}", rep.updates);
    assert!(
        rep.recent_reward > base + 2.0 && rep.success_rate > 0.3,
        "random {base:.3}, trained {:.3}, success {:.2}",
        rep.recent_reward,
        rep.success_rate
    );
    let csv = std::fs::read_to_string(dir.join("training.csv")).unwrap();
    assert!(csv.starts_with("env_step,episodes,episodic_reward,critic_loss"));
    assert!(dir.join("config.toml").exists() && dir.join(CHECKPOINT).exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The checkpoint bytes of a 1600-step toy run of `cfg` on `threads` threads.
fn checkpoint_bytes(cfg: &Config, tag: &str, threads: usize) -> Vec<u8> {
    let dir = tmp(&format!("{tag}threads{threads}"));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut env = ToyEnv::new(4, 3);
        train(&mut env, cfg, &opts(&dir, 1600)).unwrap();
    });
    let bytes = std::fs::read(dir.join(CHECKPOINT)).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    bytes
}

#[test]
fn same_seed_same_checkpoint_bytes_for_1_and_2_threads() {
    let run = |threads: usize| checkpoint_bytes(&toy_cfg(400, 64), "", threads);
    let (a, b) = (run(1), run(2));
    assert!(a == b, "checkpoints differ between 1 and 2 threads");
}

#[test]
fn batch_norm_same_checkpoint_bytes_for_1_and_2_threads() {
    let mut cfg = toy_cfg(400, 64);
    cfg.sac.batch_norm = true;
    let run = |threads: usize| checkpoint_bytes(&cfg, "bn", threads);
    let (a, b) = (run(1), run(2));
    assert!(
        a == b,
        "batch-norm checkpoints differ between 1 and 2 threads"
    );
    // The statistics were trained: they are in the file and moved off (0, 1).
    let st = safetensors::SafeTensors::deserialize(&a).unwrap();
    let t = st.tensor("actor.bn.running_mean").unwrap();
    assert!(t.data().chunks_exact(4).any(|c| c != [0u8; 4]));
}

#[test]
fn resume_continues_and_requires_a_checkpoint() {
    let dir = tmp("resume");
    let cfg = toy_cfg(400, 64);
    let mut o = opts(&dir, 1000);
    o.resume = true;
    let err = train(&mut ToyEnv::new(4, 3), &cfg, &o)
        .unwrap_err()
        .to_string();
    assert!(err.contains("no checkpoint"), "{err}");
    o.resume = false;
    let first = train(&mut ToyEnv::new(4, 3), &cfg, &o).unwrap();
    o.resume = true;
    o.steps = Some(1600);
    let second = train(&mut ToyEnv::new(4, 3), &cfg, &o).unwrap();
    assert_eq!(first.env_steps, 1000);
    assert_eq!(second.env_steps, 1600);
    assert!(second.updates > first.updates && second.episodes >= first.episodes);
    let csv = std::fs::read_to_string(dir.join("training.csv")).unwrap();
    assert_eq!(csv.matches("env_step,").count(), 1, "header once");
    assert!(csv.lines().last().unwrap().starts_with("1600,"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn non_finite_loss_stops_and_keeps_the_last_checkpoint() {
    let dir = tmp("nan");
    let mut cfg = toy_cfg(200, 32);
    cfg.sac.lr = 1e30;
    let mut o = opts(&dir, 4000);
    o.checkpoint_every = 100;
    let err = train(&mut ToyEnv::new(4, 3), &cfg, &o)
        .unwrap_err()
        .to_string();
    assert!(err.contains("non-finite loss"), "{err}");
    let before = std::fs::read(dir.join(CHECKPOINT)).unwrap();
    // The kept checkpoint loads and its weights are finite.
    let mut l = super::Learner::new(&cfg, 3, 1, 0, super::Backend::Fused).unwrap();
    l.load(&dir.join(CHECKPOINT)).unwrap();
    assert!(l.state().actor.iter().all(|x| x.is_finite()));
    assert_eq!(before, std::fs::read(dir.join(CHECKPOINT)).unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn keep_checkpoints_copies_every_interval_checkpoint() {
    let dir = tmp("keep");
    let cfg = toy_cfg(200, 32);
    let mut o = opts(&dir, 1000);
    o.checkpoint_every = 300;
    o.keep_checkpoints = true;
    train(&mut ToyEnv::new(4, 3), &cfg, &o).unwrap();
    let mut kept: Vec<String> = std::fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    kept.sort();
    // Interval checkpoints at the first step counts ≥ 300, 600, 900 (4 envs per step).
    assert_eq!(
        kept,
        [
            "step-00000300.safetensors",
            "step-00000600.safetensors",
            "step-00000900.safetensors"
        ]
    );
    // Each copy is a loadable checkpoint of its step.
    let mut l = super::Learner::new(&cfg, 3, 1, 0, super::Backend::Fused).unwrap();
    let meta = l.load(&dir.join("checkpoints").join(&kept[1])).unwrap();
    assert_eq!(meta["train.env_step"], "600");
    std::fs::remove_dir_all(&dir).unwrap();
}
