//! The tanh-squashed diagonal Gaussian policy head of SAC (Haarnoja et al.
//! 2018, appendix C; CleanRL `Actor.get_action`; docs/MODEL.md §7).
//!
//! From the actor's head `[mean | log_std_raw]` (each `act` wide) and
//! reparameterisation noise ε ~ N(0, I):
//! `log_std = clamp(log_std_raw, min, max)`, `u = mean + exp(log_std)·ε`,
//! `a = tanh(u)` and
//! `log π(a) = Σ_j [−ε_j²/2 − log_std_j − ½ln 2π − ln(1 − a_j² + 1e-6)]`.
//! The backward pass turns `∂L/∂a` and `∂L/∂log π` into `∂L/∂head`.

use crate::fastmath;

/// ½ ln(2π).
pub const HALF_LN_2PI: f32 = 0.918_938_5;
/// The epsilon of the tanh log-Jacobian `ln(1 − a² + EPS)` (CleanRL, SB3).
pub const TANH_EPS: f32 = 1e-6;

/// Saved quantities of one forward pass for the backward pass.
pub struct SgCache<'a> {
    /// Squashed actions a = tanh(u), `[rows, act]`.
    pub action: &'a mut [f32],
    /// Standard deviations exp(log_std), `[rows, act]`.
    pub std: &'a mut [f32],
    /// 1 where `log_std_raw` lay inside [min, max] (gradient passes), else 0.
    pub pass: &'a mut [f32],
    /// log π(a) per row, `[rows]`.
    pub logp: &'a mut [f32],
}

/// Sample actions and their log-probabilities for `rows` rows.
///
/// `head` is `[rows, 2·act]`, `eps` is `[rows, act]`.
pub fn forward(
    head: &[f32],
    eps: &[f32],
    act: usize,
    rows: usize,
    ls_min: f32,
    ls_max: f32,
    c: &mut SgCache,
) {
    assert!(head.len() >= rows * 2 * act && eps.len() >= rows * act);
    assert!(
        c.action.len() >= rows * act && c.std.len() >= rows * act && c.pass.len() >= rows * act
    );
    assert!(c.logp.len() >= rows);
    let n = rows * act;
    // log σ (clamped) and the gradient-pass flags, then σ = e^{log σ}.
    for r in 0..rows {
        for j in 0..act {
            let raw = head[r * 2 * act + act + j];
            let k = r * act + j;
            c.std[k] = raw.clamp(ls_min, ls_max);
            c.pass[k] = ((raw >= ls_min && raw <= ls_max) as u32) as f32;
        }
    }
    fastmath::exp_in_place(&mut c.std[..n]);
    // a = tanh(μ + σ·ε).
    for r in 0..rows {
        for j in 0..act {
            let k = r * act + j;
            c.action[k] = head[r * 2 * act + j] + c.std[k] * eps[k];
        }
    }
    fastmath::tanh_in_place(&mut c.action[..n]);
    // log π, with the tanh log-Jacobian ln(1 − a² + ε) taken a chunk at a time.
    const CHUNK: usize = 256;
    let rows_per = (CHUNK / act.max(1)).max(1);
    let mut jac = [0f32; CHUNK];
    for r0 in (0..rows).step_by(rows_per) {
        let r1 = (r0 + rows_per).min(rows);
        let m = (r1 - r0) * act;
        for (t, a) in jac[..m].iter_mut().zip(&c.action[r0 * act..r1 * act]) {
            *t = 1.0 - a * a + TANH_EPS;
        }
        fastmath::ln_in_place(&mut jac[..m]);
        for r in r0..r1 {
            let mut lp = 0f32;
            for j in 0..act {
                let ls = head[r * 2 * act + act + j].clamp(ls_min, ls_max);
                let e = eps[r * act + j];
                lp += -0.5 * e * e - ls - HALF_LN_2PI - jac[(r - r0) * act + j];
            }
            c.logp[r] = lp;
        }
    }
}

/// Backward pass: `dhead [rows, 2·act]` from `d_action [rows, act]` (∂L/∂a,
/// may be `None`) and `d_logp` (∂L/∂log π, the same for every row).
#[allow(clippy::too_many_arguments)]
pub fn backward(
    d_action: Option<&[f32]>,
    d_logp: f32,
    eps: &[f32],
    action: &[f32],
    std: &[f32],
    pass: &[f32],
    act: usize,
    rows: usize,
    dhead: &mut [f32],
) {
    assert!(dhead.len() >= rows * 2 * act);
    for r in 0..rows {
        for j in 0..act {
            let k = r * act + j;
            let a = action[k];
            let one_m = 1.0 - a * a;
            let da = d_action.map_or(0.0, |d| d[k]);
            // ∂/∂u: through tanh (da·(1 − a²)) and through −ln(1 − a² + ε).
            let du = da * one_m + d_logp * 2.0 * a * one_m / (one_m + TANH_EPS);
            dhead[r * 2 * act + j] = du;
            // ∂u/∂log_std = std·ε; ∂log π/∂log_std = −1 directly.
            dhead[r * 2 * act + act + j] = (du * std[k] * eps[k] - d_logp) * pass[k];
        }
    }
}

/// Deterministic actions `tanh(mean)` from `head [rows, 2·act]`.
pub fn deterministic(head: &[f32], act: usize, rows: usize, out: &mut [f32]) {
    for r in 0..rows {
        for j in 0..act {
            out[r * act + j] = head[r * 2 * act + j];
        }
    }
    fastmath::tanh_in_place(&mut out[..rows * act]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradients_match_finite_differences() {
        let act = 2;
        let head = [0.3f32, -0.7, -0.5, 0.2];
        let eps = [0.8f32, -1.1];
        let da = [0.4f32, -0.9];
        let dl = 0.7f32;
        let loss = |h: &[f32]| -> f64 {
            let (mut a, mut s, mut p, mut l) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 1]);
            let mut c = SgCache {
                action: &mut a,
                std: &mut s,
                pass: &mut p,
                logp: &mut l,
            };
            forward(h, &eps, act, 1, -5.0, 2.0, &mut c);
            (da[0] * a[0] + da[1] * a[1] + dl * l[0]) as f64
        };
        let (mut a, mut s, mut p, mut l) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 1]);
        let mut c = SgCache {
            action: &mut a,
            std: &mut s,
            pass: &mut p,
            logp: &mut l,
        };
        forward(&head, &eps, act, 1, -5.0, 2.0, &mut c);
        let mut dh = [0.0f32; 4];
        backward(Some(&da), dl, &eps, &a, &s, &p, act, 1, &mut dh);
        for i in 0..4 {
            let (mut hp, mut hm) = (head, head);
            hp[i] += 1e-3;
            hm[i] -= 1e-3;
            let fd = (loss(&hp) - loss(&hm)) / 2e-3;
            assert!(
                (fd - dh[i] as f64).abs() < 2e-3,
                "{i}: fd {fd} vs {}",
                dh[i]
            );
        }
    }
}
