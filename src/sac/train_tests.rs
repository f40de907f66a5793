//! Trainer tests on the toy point-mass environment: learning, bit-identical
//! checkpoints for 1 and 2 rayon threads (with and without batch norm),
//! resume and failure handling; resumed runs bit-identical to uninterrupted
//! ones on the toy env and on the merge env (`BatchEnv`).

use super::resume::RESUME;
use super::toy_env::ToyEnv;
use super::trainer::{train, TrainOptions, CHECKPOINT};
use crate::config::Config;
use crate::env::BatchEnv;
use crate::vecenv::{EpisodeLog, VecEnv};
use std::path::{Path, PathBuf};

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

/// The rows of `training.csv` in `dir` without the timing column (the last).
fn csv_rows(dir: &Path) -> Vec<String> {
    let csv = std::fs::read_to_string(dir.join("training.csv")).unwrap();
    csv.lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// Train `make(seed)` for `total` steps straight, and for `stop` steps then
/// `--resume` to `total` on an env of another seed (its state must come from
/// `resume.bin`), the first part "killed" after logging a row past its last
/// checkpoint. Returns the (straight, resumed) run folders.
fn straight_and_resumed<E: VecEnv>(
    tag: &str,
    cfg: &Config,
    (stop, total): (u64, u64),
    make: impl Fn(u64) -> E,
) -> (PathBuf, PathBuf) {
    let (a, b) = (
        tmp(&format!("{tag}-straight")),
        tmp(&format!("{tag}-resumed")),
    );
    train(&mut make(3), cfg, &opts(&a, total)).unwrap();
    train(&mut make(3), cfg, &opts(&b, stop)).unwrap();
    // A row logged after the last checkpoint by a run killed later: dropped on resume.
    let mut csv = std::fs::read_to_string(b.join("training.csv")).unwrap();
    csv.push_str(&format!("{},0,0,0,0,0,0,0,0,1\n", stop + 4));
    std::fs::write(b.join("training.csv"), csv).unwrap();
    let mut o = opts(&b, total);
    o.resume = true;
    train(&mut make(1234), cfg, &o).unwrap();
    (a, b)
}

fn assert_same_run(a: &Path, b: &Path) {
    let ckpt = |d: &Path| std::fs::read(d.join(CHECKPOINT)).unwrap();
    assert!(ckpt(a) == ckpt(b), "resumed checkpoint differs");
    assert_eq!(csv_rows(a), csv_rows(b));
    let state = |d: &Path| std::fs::read(d.join(RESUME)).unwrap();
    assert!(state(a) == state(b), "resumed {RESUME} differs");
}

#[test]
fn resume_is_bit_identical_on_the_toy_env() {
    let mut cfg = toy_cfg(400, 64);
    // Smaller than the run: the replay ring has wrapped when it is saved.
    cfg.sac.buffer_size = 700;
    let (a, b) = straight_and_resumed("toy-identical", &cfg, (1000, 2000), |s| ToyEnv::new(4, s));
    assert_same_run(&a, &b);
    assert!(csv_rows(a.as_path()).len() > 3);
    // Without resume.bin (an older run folder) resume still works, with
    // fresh replay and environments: not the same run any more.
    let c = tmp("toy-no-state");
    train(&mut ToyEnv::new(4, 3), &cfg, &opts(&c, 1000)).unwrap();
    std::fs::remove_file(c.join(RESUME)).unwrap();
    let mut o = opts(&c, 2000);
    o.resume = true;
    let rep = train(&mut ToyEnv::new(4, 3), &cfg, &o).unwrap();
    assert_eq!(rep.env_steps, 2000);
    assert!(
        std::fs::read(c.join(CHECKPOINT)).unwrap() != std::fs::read(a.join(CHECKPOINT)).unwrap()
    );
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// A tiny merge-env training setup: runs in seconds.
fn merge_cfg() -> Config {
    let mut c = Config::default();
    c.run.seed = 5;
    c.traffic.warmup_s = 10.0;
    c.sac.learning_starts = 300;
    c.sac.batch_size = 32;
    c.sac.hidden = 32;
    c.sac.buffer_size = 2000;
    c
}

#[test]
fn resume_is_bit_identical_on_the_merge_env() {
    let cfg = merge_cfg();
    let make = |seed| BatchEnv::new(&cfg, 6, seed).unwrap();
    // 6 envs: rows of training.csv at 504, 1002, 1500, …; stopping at 1002,
    // off the 500-step log grid, the resumed run must log at 1500 again.
    let (a, b) = straight_and_resumed("merge-identical", &cfg, (1002, 2400), make);
    assert_same_run(&a, &b);
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn resume_refuses_another_number_of_envs() {
    let cfg = merge_cfg();
    let dir = tmp("merge-envs");
    train(
        &mut BatchEnv::new(&cfg, 6, 1).unwrap(),
        &cfg,
        &opts(&dir, 600),
    )
    .unwrap();
    let mut o = opts(&dir, 1200);
    o.resume = true;
    let err = train(&mut BatchEnv::new(&cfg, 4, 1).unwrap(), &cfg, &o)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(RESUME)
            && err.contains("environments = 6")
            && err.contains("environments = 4"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_final_run_without_resume_state_leaves_no_resume_file() {
    let dir = tmp("noresume");
    let cfg = toy_cfg(200, 32);
    let mut o = opts(&dir, 1000);
    o.checkpoint_every = 300;
    o.keep_resume_state = false;
    train(&mut ToyEnv::new(4, 3), &cfg, &o).unwrap();
    assert!(dir.join(CHECKPOINT).exists() && !dir.join(RESUME).exists());
    // The default keeps it beside the final checkpoint.
    o.keep_resume_state = true;
    o.steps = Some(1200);
    o.resume = true;
    train(&mut ToyEnv::new(4, 3), &cfg, &o).unwrap();
    assert!(dir.join(RESUME).exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A deterministic stand-in validator: the score is a function of the
/// actor's weights only (so a resumed run scores as the straight one).
fn weight_validator(l: &super::Learner) -> crate::Result<super::Validation> {
    let h = l
        .state()
        .actor
        .iter()
        .fold(0u64, |h, w| h.rotate_left(5) ^ u64::from(w.to_bits()));
    Ok(super::Validation {
        episodes: 100,
        collisions: h % 5,
        stops: (h >> 8) % 2,
        mean_return: (h >> 16) as f64 / 1e15,
    })
}

#[test]
fn validation_keeps_the_best_learner_as_the_policy() {
    use super::validation::{Validation, BEST, CSV};
    let dir = tmp("validate");
    let mut cfg = toy_cfg(300, 32);
    cfg.run.validate_every = 400;
    let mut o = opts(&dir, 2000);
    o.checkpoint_every = 400;
    o.keep_checkpoints = true;
    let mut seen = Vec::new();
    let mut v = |l: &super::Learner| {
        let r = weight_validator(l)?;
        seen.push(r);
        Ok(r)
    };
    let rep = super::train_validated(&mut ToyEnv::new(4, 3), &cfg, &o, Some(&mut v)).unwrap();
    // Validations at 400, 800, …, 2000 (learning started at 300).
    assert_eq!(seen.len(), 5);
    let csv = std::fs::read_to_string(dir.join(CSV)).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 5);
    // The best is the first of the best scores; exactly the rows that beat
    // every earlier one are flagged.
    let mut best: Option<(usize, Validation)> = None;
    for (i, (r, row)) in seen.iter().zip(&rows).enumerate() {
        let better = best.is_none_or(|(_, b)| r.better_than(&b));
        assert_eq!(row[7], if better { "1" } else { "0" }, "row {i}");
        assert_eq!(row[2], r.collisions.to_string());
        if better {
            best = Some((i, *r));
        }
    }
    let (i, b) = best.unwrap();
    let step = 400 * (i as u64 + 1);
    assert_eq!(rep.best, Some((step, b)));
    assert_eq!(rep.policy, dir.join(BEST));
    // best.safetensors holds the learner of that step: its weights equal the
    // kept checkpoint's (the final checkpoint for the last step).
    let load = |p: &Path| {
        let mut l =
            super::Learner::new(&cfg, super::toy_env::OBS, 1, 0, super::Backend::Fused).unwrap();
        let meta = l.load(p).unwrap();
        (l.state(), meta)
    };
    let kept = if step == 2000 {
        dir.join(CHECKPOINT)
    } else {
        dir.join(format!("checkpoints/step-{step:08}.safetensors"))
    };
    let (best_state, meta) = load(&dir.join(BEST));
    assert_eq!(best_state, load(&kept).0);
    assert_eq!(Validation::from_meta(&meta), Some((step, b)));
    // The run folder's policy is the best one.
    assert_eq!(crate::policy::actor::checkpoint_path(&dir), dir.join(BEST));
    // A fresh run without validation removes the stale best and log.
    train(&mut ToyEnv::new(4, 3), &cfg, &opts(&dir, 400)).unwrap();
    assert!(!dir.join(BEST).exists() && !dir.join(CSV).exists());
    assert_eq!(
        crate::policy::actor::checkpoint_path(&dir),
        dir.join(CHECKPOINT)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn resumed_validation_is_bit_identical() {
    use super::validation::{BEST, CSV};
    let mut cfg = toy_cfg(300, 32);
    cfg.run.validate_every = 300;
    let run = |dir: &Path, steps: u64, resume: bool| {
        let mut o = opts(&dir.to_path_buf(), steps);
        o.resume = resume;
        let mut v = weight_validator;
        super::train_validated(&mut ToyEnv::new(4, 3), &cfg, &o, Some(&mut v)).unwrap()
    };
    let (a, b) = (tmp("val-straight"), tmp("val-resumed"));
    let ra = run(&a, 2400, false);
    run(&b, 900, false);
    // Killed after a validation row past its last checkpoint: dropped.
    let mut csv = std::fs::read_to_string(b.join(CSV)).unwrap();
    csv.push_str("1100,100,0,0,0,0,9,1\n");
    std::fs::write(b.join(CSV), csv).unwrap();
    let rb = run(&b, 2400, true);
    assert_eq!(ra.best, rb.best);
    assert!(ra.best.is_some());
    for f in [CSV, BEST, CHECKPOINT] {
        assert!(
            std::fs::read(a.join(f)).unwrap() == std::fs::read(b.join(f)).unwrap(),
            "{f} differs"
        );
    }
    for d in [a, b] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// Drawing the next batch and noise during an update (`update_then(.., true)`)
/// gives the same states as drawing them before each update, on both
/// backends, including across a push to the replay between runs of updates.
#[test]
fn drawing_ahead_gives_the_same_updates() {
    use super::replay::Replay;
    for backend in [super::Backend::Fused, super::Backend::Candle] {
        let cfg = toy_cfg(0, 32);
        let fill = |r: &mut Replay, k: usize| {
            let n = 64;
            let v = |s: f32| {
                (0..n * 3)
                    .map(|i| ((i * 7 + k) % 23) as f32 / s - 0.5)
                    .collect::<Vec<_>>()
            };
            let a: Vec<f32> = (0..n).map(|i| ((i + k) % 5) as f32 / 5.0 - 0.4).collect();
            let rew: Vec<f32> = (0..n).map(|i| ((i * 3 + k) % 11) as f32 / 11.0).collect();
            let term: Vec<u8> = (0..n).map(|i| (i % 9 == 0) as u8).collect();
            r.push_batch(&v(23.0), &a, &rew, &v(19.0), &term);
        };
        let mut runs = Vec::new();
        for ahead in [false, true] {
            let mut l = super::Learner::new(&cfg, 3, 1, 5, backend).unwrap();
            let mut r = Replay::new(3, 1, 1000, 32, 11);
            for round in 0..3 {
                fill(&mut r, round);
                for u in 0..6 {
                    l.update_then(&mut r, ahead && u < 5);
                }
            }
            runs.push((l.state(), r.batch.idx.clone()));
        }
        assert!(runs[0].0 == runs[1].0, "{backend:?}: states differ");
        assert_eq!(runs[0].1, runs[1].1, "{backend:?}: last batches differ");
    }
}

/// The files of a run folder that are temporary files of a write.
fn temps(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| crate::fsio::is_temp_name(n))
        .collect()
}

fn copy_dir(from: &Path, to: &Path) {
    let _ = std::fs::remove_dir_all(to);
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

fn ckpt_step(dir: &Path) -> String {
    let (_, meta) = super::checkpoint::read_meta(&dir.join(CHECKPOINT)).unwrap();
    meta["train.env_step"].clone()
}

/// The checkpoint + resume-state pair (`train_state::Run::save`): a write
/// that fails at any stage of any of the pair's files (an injected full
/// disk) names the file and the reason and leaves no temporary file and a
/// resumable folder — the previous pair, or the new checkpoint with its
/// state still in `resume.next.bin` when only the last rename failed — and
/// resuming it gives the uninterrupted run's bytes. So do the states a
/// kill between the steps leaves (made here from the two runs' files).
#[test]
fn a_failed_or_stopped_save_leaves_a_pair_that_resumes_identically() {
    use super::resume::RESUME_NEXT;
    use crate::fsio::fault::{self, Stage, STAGES};
    let mut cfg = toy_cfg(400, 64);
    cfg.sac.buffer_size = 700;
    let env = |s| ToyEnv::new(4, s);
    let straight = tmp("pair-straight");
    train(&mut env(3), &cfg, &opts(&straight, 2000)).unwrap();
    // The pair of step 1000 that every case below starts from.
    let first = tmp("pair-first");
    train(&mut env(3), &cfg, &opts(&first, 1000)).unwrap();
    let resume_to = |dir: &Path, total: u64| {
        let mut o = opts(&dir.to_path_buf(), total);
        o.resume = true;
        train(&mut env(77), &cfg, &o)
    };
    let mut cases: Vec<(&str, Stage)> = [CHECKPOINT, RESUME_NEXT]
        .iter()
        .flat_map(|&f| STAGES.map(|s| (f, s)))
        .collect();
    // resume.bin itself is only ever renamed onto (the commit's last step).
    cases.push((RESUME, Stage::Rename));
    for (k, &(file, stage)) in cases.iter().enumerate() {
        let case = format!("{file} {stage:?}");
        let d = tmp(&format!("pair-fault-{k}"));
        copy_dir(&first, &d);
        fault::inject(file, stage);
        let err = resume_to(&d, 2000).unwrap_err().to_string();
        assert!(!fault::pending(), "{case}: no such write");
        assert!(
            err.contains(file) && err.contains("no space left"),
            "{case}: {err}"
        );
        assert!(temps(&d).is_empty(), "{case}: {:?}", temps(&d));
        let committed = file == RESUME;
        assert_eq!(
            ckpt_step(&d),
            if committed { "2000" } else { "1000" },
            "{case}"
        );
        assert_eq!(d.join(RESUME_NEXT).exists(), committed, "{case}");
        if !committed {
            let same = |f: &str| {
                std::fs::read(d.join(f)).unwrap() == std::fs::read(first.join(f)).unwrap()
            };
            assert!(
                same(CHECKPOINT) && same(RESUME),
                "{case}: the previous pair changed"
            );
        }
        resume_to(&d, 2000).unwrap();
        assert_same_run(&straight, &d);
        assert!(!d.join(RESUME_NEXT).exists(), "{case}");
        std::fs::remove_dir_all(&d).unwrap();
    }
    // Stopped (killed) between the steps of the save at 2000: after step 1
    // (the new state in resume.next.bin, a temporary file of the checkpoint
    // half written), and after step 2 (the new checkpoint, the old
    // resume.bin, the new state still in resume.next.bin).
    for (k, committed) in [false, true].into_iter().enumerate() {
        let d = tmp(&format!("pair-stop-{k}"));
        copy_dir(&first, &d);
        std::fs::copy(straight.join(RESUME), d.join(RESUME_NEXT)).unwrap();
        std::fs::write(d.join(format!(".{CHECKPOINT}.tmp.1.0")), b"half").unwrap();
        if committed {
            // Its rows were logged before the checkpoint.
            for f in [CHECKPOINT, "training.csv"] {
                std::fs::copy(straight.join(f), d.join(f)).unwrap();
            }
        }
        resume_to(&d, 2000).unwrap();
        assert_same_run(&straight, &d);
        assert!(temps(&d).is_empty() && !d.join(RESUME_NEXT).exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
    for d in [straight, first] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
