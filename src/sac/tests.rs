//! Alignment tests of the SAC learner: fused kernels against candle autograd
//! (losses and gradients on identical weights, batch and noise), fitting a
//! fixed batch, the squashed-Gaussian density against an independent f64
//! change of variables, and checkpoint round-trips; the same with input
//! batch norm, plus its running statistics against a hand computation.

use super::fused::Fused;
use super::learner::{fill_normal, Backend, Learner};
use super::nets::{init_state, Dims, State};
use super::reference::{Grads, Reference, TBatch};
use super::replay::Sample;
use crate::config::{Approach, Config};
use crate::rng::SeedableRng;
use crate::rng::{uniform_in, Xoshiro256PlusPlus};
use batchsim_kernels::batch_norm as bn;
use batchsim_kernels::sac::{Batch, Hyper};

const DIMS: Dims = Dims {
    obs: 12,
    act: 2,
    hidden: 64,
};

fn hyper() -> Hyper {
    Hyper {
        gamma: 0.99,
        tau: 0.005,
        lr: 3e-4,
        log_std_min: -5.0,
        log_std_max: 2.0,
        target_entropy: -2.0,
    }
}

/// A state with targets unlike the online critics and α = 0.3.
fn state() -> State {
    let mut s = init_state(DIMS, 11, 0.3);
    let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
    for v in s.q_target.iter_mut() {
        *v += uniform_in(&mut g, -0.05, 0.05) as f32;
    }
    s
}

struct Data {
    s: Sample,
    eps_next: Vec<f32>,
    eps: Vec<f32>,
}

fn data(n: usize, seed: u64) -> Data {
    let mut g = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut s = Sample::zeros(n, DIMS.obs, DIMS.act);
    let mut u = |v: &mut [f32], lo: f64, hi: f64| {
        v.iter_mut()
            .for_each(|x| *x = uniform_in(&mut g, lo, hi) as f32)
    };
    u(&mut s.obs, -1.0, 1.0);
    u(&mut s.next_obs, -1.0, 1.0);
    u(&mut s.act, -1.0, 1.0);
    u(&mut s.rew, -1.0, 1.0);
    for (i, t) in s.term.iter_mut().enumerate() {
        *t = (i % 5 == 0) as u8 as f32;
    }
    let (mut eps_next, mut eps) = (vec![0.0; n * DIMS.act], vec![0.0; n * DIMS.act]);
    fill_normal(&mut g, &mut eps_next);
    fill_normal(&mut g, &mut eps);
    Data { s, eps_next, eps }
}

fn batch(d: &Data) -> Batch<'_> {
    Batch {
        n: d.s.n,
        obs: &d.s.obs,
        act: &d.s.act,
        rew: &d.s.rew,
        next_obs: &d.s.next_obs,
        term: &d.s.term,
        eps_next: &d.eps_next,
        eps: &d.eps,
    }
}

fn close(what: &str, a: f32, b: f32, rel: f32) {
    assert!(
        (a - b).abs() <= rel * b.abs().max(1e-3),
        "{what}: fused {a} vs candle {b}"
    );
}

fn grads_close(f: &Grads, c: &Grads) {
    assert_eq!(f.keys().collect::<Vec<_>>(), c.keys().collect::<Vec<_>>());
    for (name, gf) in f {
        let gc = &c[name];
        let scale = gc.iter().fold(0f32, |m, x| m.max(x.abs()));
        assert!(scale > 0.0, "{name}: zero gradient");
        let worst = gf
            .iter()
            .zip(gc)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            worst <= 1e-4 * scale,
            "{name}: max |Δ| {worst} vs max |g| {scale}"
        );
    }
}

/// Losses and gradients of both critic and actor/temperature evaluations
/// agree between `f` and `r` on `b`; returns the critic loss.
fn grads_agree(f: &mut Fused, r: &Reference, b: &Batch) -> f32 {
    let tb = TBatch::new(DIMS, b).unwrap();
    let (lf, qf, gf) = f.critic_grads(b);
    let (lc, qc, gc) = r.critic_grads(&tb).unwrap();
    close("critic loss", lf, lc, 1e-5);
    close("mean q", qf, qc, 1e-5);
    grads_close(&gf, &gc);
    let (af, alf, lpf, gf) = f.actor_grads(b);
    let (ac, alc, lpc, gc) = r.actor_grads(&tb).unwrap();
    close("actor loss", af, ac, 1e-5);
    close("alpha loss", alf, alc, 1e-5);
    close("mean logp", lpf, lpc, 1e-5);
    grads_close(&gf, &gc);
    lf
}

#[test]
fn fused_matches_candle_losses_and_gradients() {
    let d = data(256, 1);
    let b = batch(&d);
    let mut f = Fused::new(state(), hyper(), 256);
    let r = Reference::from_state(&state(), hyper()).unwrap();
    grads_agree(&mut f, &r, &b);
}

#[test]
fn fused_and_candle_updates_agree_and_fit_a_fixed_batch() {
    let mut d = data(256, 2);
    d.s.term.iter_mut().for_each(|t| *t = 1.0); // y = r: a pure regression target
    let b = batch(&d);
    let h = Hyper {
        lr: 2e-3,
        ..hyper()
    };
    let mut f = Fused::new(state(), h, 256);
    let mut r = Reference::from_state(&state(), h).unwrap();
    let tb = TBatch::new(DIMS, &b).unwrap();
    let (mut first, mut last) = (None, None);
    for i in 0..300 {
        let sf = f.update(&b);
        let sc = r.update(&tb).unwrap();
        if i < 3 {
            close("critic loss", sf.critic_loss, sc.critic_loss, 1e-4);
            close("actor loss", sf.actor_loss, sc.actor_loss, 1e-4);
            close("alpha", sf.alpha, sc.alpha, 1e-5);
        }
        first.get_or_insert((sf.critic_loss, sc.critic_loss));
        last = Some((sf.critic_loss, sc.critic_loss));
    }
    let ((f0, c0), (f1, c1)) = (first.unwrap(), last.unwrap());
    assert!(f1 < f0 / 10.0, "fused critic loss {f0} -> {f1}");
    assert!(c1 < c0 / 10.0, "candle critic loss {c0} -> {c1}");
    close("final critic loss", f1, c1, 0.05);
}

#[test]
fn squashed_gaussian_log_prob_matches_change_of_variables() {
    use batchsim_kernels::squashed_gaussian as sg;
    let mut g = Xoshiro256PlusPlus::seed_from_u64(3);
    for _ in 0..2000 {
        let mean = uniform_in(&mut g, -2.0, 2.0);
        let ls = uniform_in(&mut g, -2.0, 0.5);
        let mut e = [0f32; 1];
        fill_normal(&mut g, &mut e);
        let head = [mean as f32, ls as f32];
        let (mut a, mut s, mut p, mut l) = ([0f32], [0f32], [0f32], [0f32]);
        let mut c = sg::SgCache {
            action: &mut a,
            std: &mut s,
            pass: &mut p,
            logp: &mut l,
        };
        sg::forward(&head, &e, 1, 1, -5.0, 2.0, &mut c);
        // Independent: p_A(a) = N(atanh a; μ, σ) / (1 − a²), in f64 from u.
        let sigma = (head[1] as f64).exp();
        let u = head[0] as f64 + sigma * e[0] as f64;
        let ln_n = -0.5 * ((u - head[0] as f64) / sigma).powi(2)
            - sigma.ln()
            - 0.5 * (std::f64::consts::TAU).ln();
        let want = ln_n - (1.0 - u.tanh().powi(2)).ln();
        // The 1e-6 of the log-Jacobian only matters where 1 − a² is tiny.
        if (1.0 - u.tanh().powi(2)) > 1e-3 {
            assert!(
                (l[0] as f64 - want).abs() < 2e-3,
                "μ {mean} ls {ls}: {} vs {want}",
                l[0]
            );
        }
    }
    // The f64 density integrates to 1 over (−1, 1).
    let (mu, sigma) = (0.4f64, 0.7f64);
    let n = 200_000;
    let mut total = 0.0;
    for i in 0..n {
        let a = -1.0 + (i as f64 + 0.5) * 2.0 / n as f64;
        let u = a.atanh();
        let dens = (-0.5 * ((u - mu) / sigma).powi(2)).exp()
            / (sigma * (std::f64::consts::TAU).sqrt())
            / (1.0 - a * a);
        total += dens * 2.0 / n as f64;
    }
    assert!((total - 1.0).abs() < 1e-3, "{total}");
}

fn cfg(approach: Approach) -> Config {
    let mut c = Config::default();
    c.run.approach = approach;
    c
}

#[test]
fn checkpoint_round_trips_through_both_backends() {
    let dir = std::env::temp_dir().join(format!("batchsim-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let c = cfg(Approach::CoOpt);
    let mut f = Learner::new(&c, 12, 2, 9, Backend::Fused).unwrap();
    let d = data(256, 4);
    f.update_on(&d.s);
    let p1 = dir.join("a.safetensors");
    f.save(&p1).unwrap();
    let mut r = Learner::new(&c, 12, 2, 0, Backend::Candle).unwrap();
    r.load(&p1).unwrap();
    assert_eq!(r.state(), f.state());
    let p2 = dir.join("b.safetensors");
    r.save(&p2).unwrap();
    assert_eq!(std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());
    // Same actions from both backends after the load.
    let (mut oa, mut ob) = ([0f32; 4], [0f32; 4]);
    f.act(&d.s.obs[..24], 2, true, &mut oa);
    r.act(&d.s.obs[..24], 2, true, &mut ob);
    for (a, b) in oa.iter().zip(&ob) {
        assert!((a - b).abs() < 1e-5);
    }
    // Another approach / shape is refused, naming both.
    let mut other = Learner::new(&cfg(Approach::SeqAccel), 11, 1, 0, Backend::Fused).unwrap();
    let err = other.load(&p1).unwrap_err().to_string();
    assert!(
        err.contains("obs 12, act 2") && err.contains("obs 11, act 1"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `state()` with input batch norm and running statistics unlike the
/// initial ones, different per network.
fn bn_state() -> State {
    let mut s = state().with_batch_norm();
    let mut g = Xoshiro256PlusPlus::seed_from_u64(8);
    let od = DIMS.obs;
    for net in 0..bn::NETS {
        for v in &mut s.bn[bn::mean_range(net, od)] {
            *v = uniform_in(&mut g, -0.3, 0.3) as f32;
        }
        for v in &mut s.bn[bn::var_range(net, od)] {
            *v = uniform_in(&mut g, 0.2, 0.6) as f32;
        }
    }
    s
}

/// max |a − b| ≤ rel · max |b| over each parameter buffer of two states.
fn states_close(what: &str, a: &State, b: &State, rel: f32) {
    for (name, x, y) in [
        ("actor", &a.actor, &b.actor),
        ("q", &a.q, &b.q),
        ("q_target", &a.q_target, &b.q_target),
        ("bn", &a.bn, &b.bn),
    ] {
        assert_eq!(x.len(), y.len(), "{what} {name}");
        let scale = y.iter().fold(0f32, |m, v| m.max(v.abs()));
        let worst = x.iter().zip(y).fold(0f32, |m, (p, q)| m.max((p - q).abs()));
        assert!(
            worst <= rel * scale,
            "{what} {name}: max |Δ| {worst} vs max |w| {scale}"
        );
    }
    close(&format!("{what} log_alpha"), a.log_alpha, b.log_alpha, rel);
}

#[test]
fn batch_norm_fused_matches_candle_losses_gradients_and_updates() {
    let mut d = data(256, 6);
    // Observations off centre and of unequal scale, as raw features are.
    for (i, v) in
        d.s.obs
            .iter_mut()
            .chain(d.s.next_obs.iter_mut())
            .enumerate()
    {
        let j = (i % DIMS.obs) as f32;
        *v = 0.5 * j - 2.0 + (1.0 + 0.3 * j) * *v;
    }
    let b = batch(&d);
    let mut f = Fused::new(bn_state(), hyper(), 256);
    let mut r = Reference::from_state(&bn_state(), hyper()).unwrap();
    let lf = grads_agree(&mut f, &r, &b);
    // Gradient evaluations leave the running statistics alone.
    assert_eq!(f.state.bn, bn_state().bn);
    let tb = TBatch::new(DIMS, &b).unwrap();
    for i in 0..3 {
        let sf = f.update(&b);
        let sc = r.update(&tb).unwrap();
        close("critic loss", sf.critic_loss, sc.critic_loss, 1e-4);
        close("actor loss", sf.actor_loss, sc.actor_loss, 1e-4);
        close("alpha loss", sf.alpha_loss, sc.alpha_loss, 1e-4);
        states_close(
            &format!("update {i}"),
            &f.state,
            &r.to_state().unwrap(),
            1e-4,
        );
    }
    // Without batch norm the same batch gives other losses: the option is live.
    let mut off = Fused::new(state(), hyper(), 256);
    let l_off = off.critic_grads(&b).0;
    assert!((l_off - lf).abs() > 1e-3 * lf.abs(), "{l_off} vs {lf}");
}

#[test]
fn batch_norm_running_stats_match_hand_computation() {
    // A small batch: 8 rows.
    let n = 8;
    let d = data(n, 7);
    let c = {
        let mut c = cfg(Approach::CoOpt);
        c.sac.batch_norm = true;
        c.sac.batch_size = n;
        c
    };
    let od = DIMS.obs;
    // By hand, in f64: μ_j and the unbiased variance of column j of s.
    let obs = &d.s.obs;
    let col = |j: usize| (0..n).map(move |r| obs[r * od + j] as f64);
    let mu: Vec<f64> = (0..od).map(|j| col(j).sum::<f64>() / n as f64).collect();
    let var_u: Vec<f64> = (0..od)
        .map(|j| col(j).map(|v| (v - mu[j]).powi(2)).sum::<f64>() / (n - 1) as f64)
        .collect();
    for backend in [Backend::Fused, Backend::Candle] {
        let mut l = Learner::new(&c, od, DIMS.act, 3, backend).unwrap();
        assert_eq!(
            l.state().bn,
            bn::init_running(od),
            "{backend:?} starts at 0, 1"
        );
        l.update_on(&d.s);
        let s = l.state();
        for net in 0..bn::NETS {
            let (mean, var) = (
                &s.bn[bn::mean_range(net, od)],
                &s.bn[bn::var_range(net, od)],
            );
            for j in 0..od {
                let (want_m, want_v) = (0.01 * mu[j], 0.99 + 0.01 * var_u[j]);
                assert!(
                    (mean[j] as f64 - want_m).abs() < 1e-6 && (var[j] as f64 - want_v).abs() < 1e-6,
                    "{backend:?} {} feature {j}: ({}, {}) vs ({want_m}, {want_v})",
                    bn::NET_NAMES[net],
                    mean[j],
                    var[j]
                );
            }
        }
        // A second update on the same batch: r₂ = 0.99·r₁ + 0.01·batch.
        l.update_on(&d.s);
        let m2 = l.state().bn[bn::mean_range(bn::ACTOR, od)][0] as f64;
        assert!((m2 - (0.99 * 0.01 + 0.01) * mu[0]).abs() < 1e-6, "{m2}");
    }
}

#[test]
fn batch_norm_learner_fits_a_fixed_batch() {
    let mut d = data(256, 9);
    d.s.term.iter_mut().for_each(|t| *t = 1.0); // y = r: a pure regression target
                                                // Raw-scale observations: large offsets, where the normalisation matters.
    for (i, v) in d.s.obs.iter_mut().enumerate() {
        *v = 20.0 * *v + 50.0 * (i % DIMS.obs) as f32;
    }
    let b = batch(&d);
    let h = Hyper {
        lr: 2e-3,
        ..hyper()
    };
    let mut f = Fused::new(state().with_batch_norm(), h, 256);
    let mut r = Reference::from_state(&state().with_batch_norm(), h).unwrap();
    let tb = TBatch::new(DIMS, &b).unwrap();
    let (mut first, mut last) = (None, None);
    for _ in 0..300 {
        let sf = f.update(&b);
        let sc = r.update(&tb).unwrap();
        first.get_or_insert((sf.critic_loss, sc.critic_loss));
        last = Some((sf.critic_loss, sc.critic_loss));
    }
    let ((f0, c0), (f1, c1)) = (first.unwrap(), last.unwrap());
    assert!(f1 < f0 / 10.0, "fused critic loss {f0} -> {f1}");
    assert!(c1 < c0 / 10.0, "candle critic loss {c0} -> {c1}");
    close("final critic loss", f1, c1, 0.05);
    // After 300 updates on one batch the running mean is ≈ 95 % of the batch mean.
    let rm = f.state.bn[bn::mean_range(bn::ACTOR, DIMS.obs)][5];
    let mu5 = (0..256).map(|r| d.s.obs[r * DIMS.obs + 5]).sum::<f32>() / 256.0;
    close("running mean", rm, (1.0 - 0.99f32.powi(300)) * mu5, 1e-3);
}

#[test]
fn batch_norm_checkpoint_round_trips_and_mismatch_is_refused() {
    let dir = std::env::temp_dir().join(format!("batchsim-ckpt-bn-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut on = cfg(Approach::CoOpt);
    on.sac.batch_norm = true;
    let mut f = Learner::new(&on, 12, 2, 9, Backend::Fused).unwrap();
    let d = data(256, 4);
    f.update_on(&d.s);
    let p1 = dir.join("bn.safetensors");
    f.save(&p1).unwrap();
    let bytes = std::fs::read(&p1).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let rm = st.tensor("q2_target.bn.running_var").unwrap();
    assert_eq!(rm.shape(), [12]);
    let mut r = Learner::new(&on, 12, 2, 0, Backend::Candle).unwrap();
    r.load(&p1).unwrap();
    assert_eq!(r.state(), f.state());
    let p2 = dir.join("bn2.safetensors");
    r.save(&p2).unwrap();
    assert_eq!(std::fs::read(&p2).unwrap(), bytes);
    // Both backends act alike from the running statistics.
    let (mut oa, mut ob) = ([0f32; 8], [0f32; 8]);
    f.act(&d.s.obs[..48], 4, true, &mut oa);
    r.act(&d.s.obs[..48], 4, true, &mut ob);
    for (a, b) in oa.iter().zip(&ob) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    // On into off and off into on are refused, naming the difference.
    let mut off = Learner::new(&cfg(Approach::CoOpt), 12, 2, 0, Backend::Fused).unwrap();
    let err = off.load(&p1).unwrap_err().to_string();
    assert!(
        err.contains("sac.batch_norm = true") && err.contains("sac.batch_norm = false"),
        "{err}"
    );
    let p3 = dir.join("plain.safetensors");
    off.save(&p3).unwrap();
    let err = f.load(&p3).unwrap_err().to_string();
    assert!(
        err.contains("holds approach co-opt, obs 12, act 2, hidden 64, sac.batch_norm = false")
            && err
                .contains("needs approach co-opt, obs 12, act 2, hidden 64, sac.batch_norm = true"),
        "{err}"
    );
    // A file without batch norm has no statistics and no batch_norm metadata.
    let plain = std::fs::read(&p3).unwrap();
    let st = safetensors::SafeTensors::deserialize(&plain).unwrap();
    assert!(st.names().iter().all(|n| !n.contains(".bn.")));
    let (_, meta) = super::checkpoint::read_meta(&p3).unwrap();
    assert!(!meta.contains_key("batch_norm"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The learner folds the actor's weights into its moving average after
/// every update (checked against the recurrence over the recorded weights),
/// saves and restores it bit for bit, and acting switches to it on request;
/// with `sac.actor_ema_horizon = 0` the file carries no average.
#[test]
fn actor_average_is_kept_saved_restored_and_used_for_acting() {
    let dir = std::env::temp_dir().join(format!("batchsim-ema-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut c = cfg(Approach::CoOpt);
    c.sac.actor_ema_horizon = 3.0;
    let mut f = Learner::new(&c, 12, 2, 9, Backend::Fused).unwrap();
    let d = data(256, 4);
    let mut want: Vec<f64> = vec![];
    for t in 1..=40u64 {
        f.update_on(&d.s);
        let a = f.state().actor;
        let tau = 1.0 / (t as f64 * 0.1).clamp(1.0, 3.0);
        if want.is_empty() {
            want = vec![0.0; a.len()];
        }
        for (w, &x) in want.iter_mut().zip(&a) {
            *w += tau * (f64::from(x) - *w);
        }
    }
    let ema = f.actor_average().unwrap();
    assert_eq!(ema.updates(), 40);
    assert_eq!(ema.weights(), &want[..]);
    let last = f.state().actor;
    assert!(
        ema.weights_f32() != last,
        "the average lags the last weights"
    );

    let p = dir.join("ema.safetensors");
    f.save(&p).unwrap();
    let mut g = Learner::new(&c, 12, 2, 0, Backend::Fused).unwrap();
    g.load(&p).unwrap();
    assert_eq!(g.actor_average(), f.actor_average());
    assert!(g.act_with_average().unwrap());
    assert_eq!(g.state().actor, f.actor_average().unwrap().weights_f32());
    // Acting with the average differs from acting with the last weights.
    let (mut oa, mut ob) = ([0f32; 8], [0f32; 8]);
    f.act(&d.s.obs[..48], 4, true, &mut oa);
    g.act(&d.s.obs[..48], 4, true, &mut ob);
    assert!(oa != ob);

    // Horizon 0: nothing kept, nothing saved, acting keeps the last weights.
    c.sac.actor_ema_horizon = 0.0;
    let mut h = Learner::new(&c, 12, 2, 9, Backend::Fused).unwrap();
    h.update_on(&d.s);
    assert!(h.actor_average().is_none());
    let p0 = dir.join("none.safetensors");
    h.save(&p0).unwrap();
    let bytes = std::fs::read(&p0).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    assert!(st.names().iter().all(|n| !n.starts_with("ema.")));
    assert!(!h.act_with_average().unwrap());
    std::fs::remove_dir_all(&dir).unwrap();
}
