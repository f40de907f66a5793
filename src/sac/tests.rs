//! Alignment tests of the SAC learner: fused kernels against candle autograd
//! (losses and gradients on identical weights, batch and noise), fitting a
//! fixed batch, the squashed-Gaussian density against an independent f64
//! change of variables, and checkpoint round-trips.

use super::fused::Fused;
use super::learner::{fill_normal, Backend, Learner};
use super::nets::{init_state, Dims, State};
use super::reference::{Grads, Reference, TBatch};
use super::replay::Sample;
use crate::config::{Approach, Config};
use crate::rng::SeedableRng;
use crate::rng::{uniform_in, Xoshiro256PlusPlus};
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

#[test]
fn fused_matches_candle_losses_and_gradients() {
    let d = data(256, 1);
    let b = batch(&d);
    let mut f = Fused::new(state(), hyper(), 256);
    let r = Reference::from_state(&state(), hyper()).unwrap();
    let tb = TBatch::new(DIMS, &b).unwrap();
    let (lf, qf, gf) = f.critic_grads(&b);
    let (lc, qc, gc) = r.critic_grads(&tb).unwrap();
    close("critic loss", lf, lc, 1e-5);
    close("mean q", qf, qc, 1e-5);
    grads_close(&gf, &gc);
    let (af, alf, lpf, gf) = f.actor_grads(&b);
    let (ac, alc, lpc, gc) = r.actor_grads(&tb).unwrap();
    close("actor loss", af, ac, 1e-5);
    close("alpha loss", alf, alc, 1e-5);
    close("mean logp", lpf, lpc, 1e-5);
    grads_close(&gf, &gc);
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
