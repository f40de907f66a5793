//! Polyak averaging of the target critics (SPEC §7, τ = 0.005), as CleanRL:
//! `target ← τ·online + (1 − τ)·target`.

/// `target[i] = tau * online[i] + (1 - tau) * target[i]`.
pub fn polyak(tau: f32, online: &[f32], target: &mut [f32]) {
    assert_eq!(online.len(), target.len());
    let keep = 1.0 - tau;
    for (t, o) in target.iter_mut().zip(online) {
        *t = tau * *o + keep * *t;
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
