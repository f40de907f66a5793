//! Polyak averaging of the target critics (docs/MODEL.md §7, τ = 0.005), as CleanRL:
//! `target ← τ·online + (1 − τ)·target`.

crate::fastmath::slice_loop! {
    /// `target[i] = tau * online[i] + (1 - tau) * target[i]` (compiled for
    /// each vector width, the same IEEE operations in each).
    pub fn polyak(tau: f32, online: &[f32], target: &mut [f32]) {
        assert_eq!(online.len(), target.len());
        let keep = 1.0 - tau;
        for (t, o) in target.iter_mut().zip(online) {
            *t = tau * *o + keep * *t;
        }
    }
}

crate::fastmath::slice_loop! {
    /// `out[i] += x[i]` (compiled for each vector width).
    pub fn add_assign(out: &mut [f32], x: &[f32]) {
        for (o, v) in out.iter_mut().zip(x) {
            *o += *v;
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn moves_toward_online() {
        let mut t = [0.0f32, 10.0];
        super::polyak(0.5, &[2.0, 0.0], &mut t);
        assert_eq!(t, [1.0, 5.0]);
    }
}
