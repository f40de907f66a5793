//! Behaviour, determinism and robustness of the batched merge environment
//! (issue 3; docs/MODEL.md §1, §4–§6).

use batchsim::env::{BatchEnv, EpisodeStats, Outcome};
use batchsim::policy::Baseline;
use batchsim::vecenv::VecEnv;
use batchsim::{Approach, Config};

fn cfg_with(approach: Approach, sets: &[&str]) -> Config {
    let mut s: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    s.push(format!("run.approach=\"{}\"", approach.name()));
    Config::load(None, &s).unwrap()
}

/// Run `steps` steps of `policy`; return every finished episode and a hash of the observations.
fn run(env: &mut BatchEnv, cfg: &Config, policy: &str, steps: usize) -> (Vec<EpisodeStats>, u64) {
    let mut pol = Baseline::parse(policy, cfg, 9).unwrap();
    let mut act = vec![0f32; env.num_envs() * env.act_dim()];
    let mut eps = Vec::new();
    let mut h: u64 = 0xcbf29ce484222325;
    for _ in 0..steps {
        pol.act(
            &env.params().powertrain,
            cfg.run.approach,
            env.observations(),
            &mut act,
        );
        env.step_checked(&act).unwrap();
        eps.extend(env.finished().copied());
        for x in env.observations().iter().chain(env.rewards()) {
            h = (h ^ x.to_bits() as u64).wrapping_mul(0x100000001b3);
        }
    }
    (eps, h)
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn deterministic_across_threads_blocks_and_simd() {
    for approach in Approach::ALL {
        let cfg = cfg_with(approach, &["traffic.warmup_s=20"]);
        let reference = in_pool(1, || {
            let mut env = BatchEnv::with_block_size(&cfg, 37, 5, 32).unwrap();
            run(&mut env, &cfg, "idm", 400)
        });
        assert!(
            reference.0.len() > 20,
            "too few episodes: {}",
            reference.0.len()
        );
        // The reference uses the widest build the CPU has (AVX-512 where
        // there is one); the AVX2 and portable builds and the per-phase
        // clock of `bench env --phases` must not change a result.
        for (threads, block, simd, avx512, timed) in [
            (2, 32, true, true, false),
            (2, 1, true, true, false),
            (2, 32, true, false, false),
            (1, 5, true, false, false),
            (1, 7, false, false, false),
            (2, 64, false, false, false),
            (2, 32, true, true, true),
            (1, 7, false, false, true),
        ] {
            let (got, ticks) = in_pool(threads, || {
                let mut env = BatchEnv::with_block_size(&cfg, 37, 5, block).unwrap();
                env.set_simd(simd);
                env.set_avx512(avx512);
                env.set_phase_timing(timed);
                let got = run(&mut env, &cfg, "idm", 400);
                (got, env.phase_ticks())
            });
            let what = format!(
                "{approach}: threads {threads} block {block} simd {simd} avx512 {avx512} timed {timed}"
            );
            assert_eq!(got.1, reference.1, "{what}");
            assert_eq!(got.0, reference.0, "{what}");
            // Every phase ran (episodes ended, so buffers and resets too) and
            // was charged; untimed environments charge nothing.
            assert_eq!(ticks.iter().all(|&t| t > 0), timed, "{what}: {ticks:?}");
            assert_eq!(ticks.iter().any(|&t| t > 0), timed, "{what}: {ticks:?}");
        }
        let other = in_pool(2, || {
            let mut env = BatchEnv::with_block_size(&cfg, 37, 6, 32).unwrap();
            run(&mut env, &cfg, "idm", 400)
        });
        assert_ne!(other.1, reference.1, "different seeds must differ");
    }
}

/// Where a merging vehicle at `d` stands relative to SUMO's junction
/// (docs/MODEL.md §1): on the ramp before it, its front on the junction, its
/// front past the end with its back still on the junction, beyond.
fn region(cfg: &Config, d: f64) -> usize {
    let g = &cfg.geometry;
    if d < g.junction_start {
        0
    } else if d < g.junction_end {
        1
    } else if d - g.vehicle_length < g.junction_end {
        2
    } else {
        3
    }
}

/// Every build (AVX-512, AVX2, portable) gives the same bits at every step,
/// traffic columns included, with merging vehicles before the junction, on
/// it, with their backs on it past its end and beyond; and the traffic
/// steps of each of these took place (counted from the merging vehicles'
/// positions at the start of each step).
#[test]
fn merge_steps_around_the_junction_are_identical_across_builds() {
    let cfg = cfg_with(Approach::SeqAccel, &["traffic.warmup_s=20"]);
    let run = |simd: bool, avx512: bool| {
        let mut env = BatchEnv::with_block_size(&cfg, 29, 17, 8).unwrap();
        env.set_simd(simd);
        env.set_avx512(avx512);
        let mut pol = Baseline::parse("idm", &cfg, 3).unwrap();
        let mut act = vec![0f32; env.num_envs() * env.act_dim()];
        let mut states = Vec::new();
        let mut seen = [0usize; 4];
        for _ in 0..300 {
            for e in 0..env.num_envs() {
                seen[region(&cfg, env.merging_state(e).0)] += 1;
            }
            pol.act(
                &env.params().powertrain,
                cfg.run.approach,
                env.observations(),
                &mut act,
            );
            env.step_checked(&act).unwrap();
            states.push(env.save_state());
        }
        (states, seen)
    };
    let (reference, seen) = run(true, true);
    // Thousands of steps before the junction, hundreds on it, tens with the
    // back on it (5 m at ≈ 25 m/s: two steps per episode), many beyond.
    assert!(
        seen[0] > 2000 && seen[1] > 300 && seen[2] > 40 && seen[3] > 1000,
        "{seen:?}"
    );
    for (simd, avx512) in [(true, false), (false, false)] {
        let (got, _) = run(simd, avx512);
        for (k, (a, b)) in got.iter().zip(&reference).enumerate() {
            assert!(
                a == b,
                "simd {simd} avx512 {avx512}: state differs after step {k}"
            );
        }
    }
}

#[test]
fn full_braking_ends_in_a_stop() {
    let cfg = cfg_with(
        Approach::SeqAccel,
        &["traffic.arrival_rate=0", "traffic.warmup_s=0"],
    );
    let mut env = BatchEnv::new(&cfg, 8, 1).unwrap();
    let (eps, _) = run(&mut env, &cfg, "constant:-4.5", 80);
    assert!(eps.len() >= 8);
    for e in &eps[..8] {
        assert_eq!(e.outcome, Outcome::Stop, "{e:?}");
        // About v0/4.5 seconds of braking (v0 ∈ [22.35, 26.82]).
        assert!((45..=65).contains(&e.steps), "{}", e.steps);
        assert!((e.terms.terminal + 1.0).abs() < 1e-12);
    }
}

#[test]
fn holding_29_mps_into_a_dense_platoon_collides() {
    let cfg = cfg_with(
        Approach::CoOpt,
        &[
            "traffic.arrival_rate=5",
            "run.init_speed_min=29",
            "run.init_speed_max=29",
        ],
    );
    let mut env = BatchEnv::new(&cfg, 64, 2).unwrap();
    let (eps, _) = run(&mut env, &cfg, "constant:0", 300);
    let n = eps.len() as f64;
    let coll = eps
        .iter()
        .filter(|e| e.outcome == Outcome::Collision)
        .count() as f64;
    assert!(
        n > 60.0 && coll / n > 0.8,
        "collision share {} of {n}",
        coll / n
    );
    for e in eps.iter().filter(|e| e.outcome == Outcome::Collision) {
        assert!(
            e.steps >= 25,
            "collides only once in the junction: {}",
            e.steps
        );
    }
}

#[test]
fn empty_road_free_merge_succeeds_with_virtual_vehicles_on_circle() {
    let cfg = cfg_with(
        Approach::CoOpt,
        &["traffic.arrival_rate=0", "traffic.warmup_s=0"],
    );
    let mut env = BatchEnv::new(&cfg, 4, 3).unwrap();
    let obs = env.observations().to_vec();
    for row in obs.chunks(12) {
        let o = batchsim::env::observation::ObsView::from_row(row);
        let p = env.params().layout.position(o.d);
        for x in [o.d_p1, o.d_p2, o.d_f1, o.d_f2] {
            let r = ((x - p.x).powi(2) + p.y.powi(2)).sqrt();
            assert!(
                (r - 200.0).abs() < 0.01,
                "virtual vehicle off the circle: {r}"
            );
        }
        assert!((o.v_p1 - 29.06).abs() < 1e-4);
    }
    let (eps, _) = run(&mut env, &cfg, "constant:0", 120);
    assert!(eps.len() >= 4);
    assert!(eps
        .iter()
        .all(|e| e.outcome == Outcome::Success && !e.merge_behind));
}

#[test]
fn random_actions_never_give_nan_and_truncation_is_kept_apart() {
    for approach in Approach::ALL {
        let cfg = cfg_with(approach, &["traffic.warmup_s=10", "run.episode_s=7"]);
        let mut env = BatchEnv::new(&cfg, 64, 4).unwrap();
        let mut pol = Baseline::parse("random", &cfg, 1).unwrap();
        let mut act = vec![0f32; 64 * approach.act_dim()];
        let (mut trunc, mut term) = (0, 0);
        for _ in 0..300 {
            pol.act(
                &env.params().powertrain,
                approach,
                env.observations(),
                &mut act,
            );
            env.step_checked(&act).unwrap();
            assert!(env.observations().iter().all(|x| x.is_finite()));
            assert!(env.final_observations().iter().all(|x| x.is_finite()));
            assert!(env.rewards().iter().all(|x| x.is_finite()));
            for i in 0..64 {
                assert!(env.terminated()[i] + env.truncated()[i] <= 1);
                trunc += env.truncated()[i] as usize;
                term += env.terminated()[i] as usize;
            }
            for e in env.finished() {
                assert_eq!(e.outcome == Outcome::Truncated, e.steps == 70, "{e:?}");
                let (_, _, _, soc, _) = env.merging_state(e.env);
                assert!((0.0..=1.0).contains(&soc));
            }
        }
        assert!(
            trunc > 0 && term > 0,
            "{approach}: trunc {trunc} term {term}"
        );
    }
}

#[test]
fn bad_actions_are_rejected_before_stepping() {
    let cfg = Config::default();
    let mut env = BatchEnv::new(&cfg, 3, 0).unwrap();
    let before = env.observations().to_vec();
    let e = env.step_checked(&[0.0; 5]).unwrap_err().to_string();
    assert!(e.contains("expected 3 envs × 2 = 6"), "{e}");
    let e = env
        .step_checked(&[0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0])
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-finite") && e.contains("env 1"), "{e}");
    assert_eq!(before, env.observations());
    assert!(BatchEnv::new(&cfg, 0, 0)
        .unwrap_err()
        .to_string()
        .contains("envs"));
}

#[test]
fn episode_costs_are_sums_of_step_costs() {
    let cfg = cfg_with(Approach::SeqAccel, &["traffic.warmup_s=10"]);
    let mut env = BatchEnv::new(&cfg, 1, 8).unwrap();
    env.record_info(true);
    let mut pol = Baseline::parse("idm", &cfg, 0).unwrap();
    let mut act = vec![0f32; 1];
    let (mut fuel, mut elec, mut jerk, mut n) = (0.0, 0.0, 0.0, 0u32);
    let mut checked = 0;
    for _ in 0..2000 {
        pol.act(
            &env.params().powertrain,
            Approach::SeqAccel,
            env.observations(),
            &mut act,
        );
        env.step_checked(&act).unwrap();
        let info = *env.info(0).unwrap();
        fuel += info.cost_fuel;
        elec += info.cost_elec;
        jerk += info.jerk.abs();
        n += 1;
        if let Some(e) = env.finished().next() {
            assert_eq!(e.steps, n);
            assert!((e.cost_fuel - fuel).abs() < 1e-12 && (e.cost_elec - elec).abs() < 1e-12);
            assert!((e.mean_abs_jerk - jerk / n as f64).abs() < 1e-9);
            assert!(e.cost_fuel >= 0.0);
            (fuel, elec, jerk, n) = (0.0, 0.0, 0.0, 0);
            checked += 1;
        }
    }
    assert!(checked > 10);
}

/// `reseed(s)` of a stepped batch is `BatchEnv::new(.., s)`: the same whole
/// state and output columns, the same episodes afterwards, and the output
/// columns at the same addresses as before (the Python package's numpy
/// views of them stay valid across `reset(seed=...)`).
#[test]
fn reseed_equals_a_new_batch_and_keeps_the_columns_in_place() {
    for approach in Approach::ALL {
        let cfg = cfg_with(approach, &["traffic.warmup_s=20"]);
        let mut env = BatchEnv::with_block_size(&cfg, 37, 5, 16).unwrap();
        run(&mut env, &cfg, "idm", 150);
        let ptrs = |e: &BatchEnv| {
            [
                e.observations().as_ptr() as usize,
                e.final_observations().as_ptr() as usize,
                e.rewards().as_ptr() as usize,
                e.terminated().as_ptr() as usize,
                e.truncated().as_ptr() as usize,
            ]
        };
        let before = ptrs(&env);
        env.reseed(11);
        assert_eq!(ptrs(&env), before, "{approach:?}: columns moved");
        let mut fresh = BatchEnv::with_block_size(&cfg, 37, 11, 16).unwrap();
        assert!(
            env.save_state() == fresh.save_state(),
            "{approach:?}: state"
        );
        assert_eq!(env.observations(), fresh.observations());
        assert_eq!(env.final_observations(), fresh.final_observations());
        assert_eq!(env.rewards(), fresh.rewards());
        assert_eq!(env.terminated(), fresh.terminated());
        let a = run(&mut env, &cfg, "idm", 200);
        let b = run(&mut fresh, &cfg, "idm", 200);
        assert!(a.0.len() > 10, "{approach:?}: {} episodes", a.0.len());
        assert_eq!(a, b, "{approach:?}: after reseeding");
    }
}
