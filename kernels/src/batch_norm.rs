//! Input batch normalisation of the SAC networks (Ioffe & Szegedy 2015; the
//! paper's optional batch norm, docs/MODEL.md §7, `sac.batch_norm`): a `BatchNorm1d`
//! over the *observation* part of the input of the actor, both critics and
//! both target critics, before their first dense layer. The action part of a
//! critic's input is never normalised.
//!
//! - Batch statistics: per feature the batch mean μ and biased variance σ²,
//!   `x̂ = (x − μ) / √(σ² + ε)`, ε = [`EPS`].
//! - Running statistics (PyTorch `BatchNorm1d` with momentum m = [`MOMENTUM`]):
//!   `mean ← (1 − m)·mean + m·μ`, `var ← (1 − m)·var + m·σ²·n/(n − 1)` (the
//!   unbiased batch variance); they start at mean 0, var 1, and normalise as
//!   `x̂ = (x − mean) / √(var + ε)`.
//!
//! Where each is used in an update (`sac::update`):
//! - online critics on (s, a) in the critic loss, the actor on s and the
//!   critics on (s, ã) in the actor loss: batch statistics of the batch's
//!   observations s (one μ, σ² serves all, as all see the same s);
//! - the actor on s' (sampling a' for the critic target) and the target
//!   critics on (s', a'): their own running statistics (no-gradient
//!   passes behave like evaluation, so the target does not depend on which
//!   other rows share the batch);
//! - after the update, the running statistics of the actor, q1 and q2 take one
//!   momentum step toward (μ, σ²), and each target critic's are copied from
//!   its online critic (Stable-Baselines3 copies them with τ = 1, its issue
//!   #996); polyak τ applies to weights only;
//! - acting (training rollouts, evaluation): the actor's running statistics.
//!
//! No learnable scale γ or shift β: `W·(γ ⊙ x̂ + β) + b = (W·diag γ)·x̂ +
//! (W·β + b)` is a reparameterisation of the first dense layer that adds no
//! expressiveness. And since only observations (data) are normalised, no
//! gradient flows into or through the normalisation: the first layer's
//! weight gradient reads x̂, nothing else changes in the backward passes.
//!
//! Batch statistics are accumulated in f64 in row order over the whole
//! batch (two passes: mean, then squared deviations), so they do not depend
//! on the thread count.

use std::ops::Range;

/// ε added to the variance before the square root.
pub const EPS: f32 = 1e-5;
/// Momentum of the running statistics (PyTorch convention: weight of the batch).
pub const MOMENTUM: f32 = 0.01;

/// Networks with an input batch norm, in `State::bn` order.
pub const NETS: usize = 5;
/// Index of the actor's statistics.
pub const ACTOR: usize = 0;
/// Indices of the online critics q1, q2.
pub const Q: [usize; 2] = [1, 2];
/// Indices of the target critics q1_target, q2_target.
pub const Q_TARGET: [usize; 2] = [3, 4];
/// Tensor-name prefixes of the networks, in `State::bn` order.
pub const NET_NAMES: [&str; NETS] = ["actor", "q1", "q2", "q1_target", "q2_target"];

/// Range of network `net`'s `[mean | var]` in `State::bn` (`obs` features each).
pub fn net_range(net: usize, obs: usize) -> Range<usize> {
    2 * net * obs..(2 * net + 2) * obs
}

/// Range of network `net`'s running mean in `State::bn`.
pub fn mean_range(net: usize, obs: usize) -> Range<usize> {
    2 * net * obs..(2 * net + 1) * obs
}

/// Range of network `net`'s running variance in `State::bn`.
pub fn var_range(net: usize, obs: usize) -> Range<usize> {
    (2 * net + 1) * obs..(2 * net + 2) * obs
}

/// Fresh running statistics of all [`NETS`] networks: mean 0, variance 1.
pub fn init_running(obs: usize) -> Vec<f32> {
    let mut bn = vec![0f32; NETS * 2 * obs];
    for net in 0..NETS {
        bn[var_range(net, obs)].fill(1.0);
    }
    bn
}

/// Per-column mean and biased variance of `x [rows, width]` into `mean`,
/// `var` (f64 accumulation in row order).
pub fn batch_stats(x: &[f32], rows: usize, width: usize, mean: &mut [f32], var: &mut [f32]) {
    assert!(rows > 0 && x.len() >= rows * width && mean.len() >= width && var.len() >= width);
    for j in 0..width {
        let col = || (0..rows).map(|r| x[r * width + j] as f64);
        let mu = col().sum::<f64>() / rows as f64;
        let v = col().map(|v| (v - mu) * (v - mu)).sum::<f64>() / rows as f64;
        (mean[j], var[j]) = (mu as f32, v as f32);
    }
}

/// `std[j] = √(var[j] + ε)`.
pub fn std_of(var: &[f32], std: &mut [f32]) {
    for (s, v) in std.iter_mut().zip(var) {
        *s = (*v + EPS).sqrt();
    }
}

/// `out[r, j] = (x[r, j] − mean[j]) / std[j]` for `rows` rows of `width`.
pub fn normalize(x: &[f32], rows: usize, width: usize, mean: &[f32], std: &[f32], out: &mut [f32]) {
    let (mean, std) = (&mean[..width], &std[..width]);
    for (o, xr) in out[..rows * width]
        .chunks_exact_mut(width)
        .zip(x[..rows * width].chunks_exact(width))
    {
        for j in 0..width {
            o[j] = (xr[j] - mean[j]) / std[j];
        }
    }
}

/// One momentum step of running statistics `mean`, `var` toward the batch
/// mean `b_mean` and biased variance `b_var` of `n ≥ 2` rows.
pub fn update_running(mean: &mut [f32], var: &mut [f32], b_mean: &[f32], b_var: &[f32], n: usize) {
    assert!(n >= 2, "running variance needs a batch of at least 2 rows");
    let keep = 1.0 - MOMENTUM;
    let w_var = (MOMENTUM as f64 * n as f64 / (n - 1) as f64) as f32;
    for (m, b) in mean.iter_mut().zip(b_mean) {
        *m = keep * *m + MOMENTUM * *b;
    }
    for (v, b) in var.iter_mut().zip(b_var) {
        *v = keep * *v + w_var * *b;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_update_matches_hand_computation() {
        // Two features over 4 rows: column 0 = 1, 2, 3, 6; column 1 = −1, −1, 1, 1.
        let x = [1.0, -1.0, 2.0, -1.0, 3.0, 1.0, 6.0, 1.0];
        let (mut mean, mut var) = ([0f32; 2], [0f32; 2]);
        batch_stats(&x, 4, 2, &mut mean, &mut var);
        // μ = (3, 0); biased σ² = ((4 + 1 + 0 + 9) / 4, 1) = (3.5, 1).
        assert_eq!(mean, [3.0, 0.0]);
        assert_eq!(var, [3.5, 1.0]);
        let mut bn = init_running(2);
        let (m, v) = bn.split_at_mut(2);
        update_running(m, &mut v[..2], &mean, &var, 4);
        // mean = 0.99·0 + 0.01·μ; var = 0.99·1 + 0.01·σ²·4/3 (unbiased 14/3, 4/3).
        let want = [0.03, 0.0, 0.99 + 0.01 * 14.0 / 3.0, 0.99 + 0.01 * 4.0 / 3.0];
        for (g, w) in bn[..4].iter().zip(want) {
            assert!((g - w).abs() < 1e-7, "{g} vs {w}");
        }
        // The other networks are untouched.
        assert_eq!(&bn[4..], &init_running(2)[4..]);
        let mut std = [0f32; 2];
        std_of(&var, &mut std);
        let mut out = [0f32; 8];
        normalize(&x, 4, 2, &mean, &std, &mut out);
        let s0 = (3.5f32 + EPS).sqrt();
        assert_eq!(out[0], (1.0 - 3.0) / s0);
        assert_eq!(out[6], (6.0 - 3.0) / s0);
        // A normalised batch has mean 0 and biased variance σ²/(σ² + ε).
        let (mut m2, mut v2) = ([0f32; 2], [0f32; 2]);
        batch_stats(&out, 4, 2, &mut m2, &mut v2);
        assert!(m2[0].abs() < 1e-6 && (v2[0] - 3.5 / (3.5 + EPS)).abs() < 1e-6);
    }

    #[test]
    fn layout_covers_every_network_once() {
        let obs = 3;
        let mut seen = vec![0u8; NETS * 2 * obs];
        for net in 0..NETS {
            for r in [mean_range(net, obs), var_range(net, obs)] {
                seen[r].iter_mut().for_each(|x| *x += 1);
            }
        }
        assert!(seen.iter().all(|&x| x == 1));
        assert_eq!(NET_NAMES[ACTOR], "actor");
        assert_eq!(NET_NAMES[Q_TARGET[1]], "q2_target");
    }
}
