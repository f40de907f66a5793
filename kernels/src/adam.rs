//! Adam (Kingma & Ba 2015) exactly as PyTorch's `torch.optim.Adam` with
//! default betas (0.9, 0.999), eps 1e-8 and no weight decay, the optimiser of
//! CleanRL's `sac_continuous_action.py` (docs/MODEL.md §7: lr 3e-4 for all three).
//!
//! `m ← β₁m + (1−β₁)g`, `v ← β₂v + (1−β₂)g²`,
//! `p ← p − (lr / (1−β₁ᵗ)) · m / (√v / √(1−β₂ᵗ) + eps)`.

/// Hyper-parameters of one Adam optimiser.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamParams {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl AdamParams {
    /// PyTorch defaults with learning rate `lr`.
    pub fn with_lr(lr: f32) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// One Adam step at step count `t` (1-based) over flat slices of equal length.
pub fn adam_step(h: &AdamParams, t: u64, p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
    assert!(t >= 1);
    assert!(p.len() == g.len() && p.len() == m.len() && p.len() == v.len());
    let bc1 = 1.0 - (h.beta1 as f64).powi(t.min(i32::MAX as u64) as i32);
    let bc2 = 1.0 - (h.beta2 as f64).powi(t.min(i32::MAX as u64) as i32);
    let step = (h.lr as f64 / bc1) as f32;
    let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
            // SAFETY: features detected; lengths asserted equal.
            unsafe { crate::adam512::adam(h, step, inv_sqrt_bc2, p, g, m, v) };
            return;
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: features detected; lengths asserted equal.
            unsafe { adam_avx2(h, step, inv_sqrt_bc2, p, g, m, v) };
            return;
        }
    }
    adam_body(h, step, inv_sqrt_bc2, p, g, m, v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn adam_avx2(
    h: &AdamParams,
    step: f32,
    isb: f32,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    adam_body(h, step, isb, p, g, m, v)
}

#[inline(always)]
pub(crate) fn adam_body(
    h: &AdamParams,
    step: f32,
    isb: f32,
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
) {
    let (b1, b2, eps) = (h.beta1, h.beta2, h.eps);
    for (((pi, &gi), mi), vi) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let mn = b1 * *mi + (1.0 - b1) * gi;
        let vn = b2 * *vi + (1.0 - b2) * gi * gi;
        *mi = mn;
        *vi = vn;
        *pi -= step * mn / (vn.sqrt() * isb + eps);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_times_sign() {
        // At t = 1, m̂ = g and v̂ = g², so the step is lr·g/(|g| + eps) ≈ lr·sign(g).
        let h = AdamParams::with_lr(0.1);
        let mut p = [1.0f32, 1.0, 1.0];
        let g = [2.0f32, -0.5, 0.0];
        let (mut m, mut v) = ([0.0; 3], [0.0; 3]);
        adam_step(&h, 1, &mut p, &g, &mut m, &mut v);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-6 && p[2] == 1.0);
    }

    #[test]
    fn minimises_a_quadratic() {
        let h = AdamParams::with_lr(0.05);
        let mut p = [3.0f32];
        let (mut m, mut v) = ([0.0], [0.0]);
        for t in 1..=2000 {
            let g = [2.0 * (p[0] - 1.0)];
            adam_step(&h, t, &mut p, &g, &mut m, &mut v);
        }
        assert!((p[0] - 1.0).abs() < 1e-3, "{}", p[0]);
    }
}
