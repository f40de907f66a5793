//! Longitudinal dynamics of the merging vehicle (docs/MODEL.md §3, paper Section II-C, Eqn. 6):
//!
//! m·a = P_d·η_t^k / v − F_res(v),  F_res(v) = ½ρC_dA v² + (μ + μ₂ v) m g cosθ + m g sinθ,
//! with k = 1 for P_d ≥ 0 and k = −1 for P_d < 0.
//!
//! **Speed guard.** The division by v uses max(v, v_floor) (`phev.v_floor`,
//! 0.1 m/s by default), so a standing vehicle with a positive demand gets a
//! finite acceleration. The inverse map uses the same guarded speed, which
//! makes `accel(v, inverse_power(v, a)) == a` for every v ≥ 0 (for v ≥ v_floor
//! it is exactly the paper's P_d = (m a + F_res(v))·v / η_t^k). The resistance
//! itself uses the true speed. The caller integrates v_new = max(0, v + a·Δt).

use super::Powertrain;

impl Powertrain {
    /// Resistance force F_res(v) = ½ρC_dA v² + (μ + μ₂ v) m g cosθ + m g sinθ \[N]
    /// at speed `v` [m/s].
    #[inline]
    pub fn resistance(&self, v: f64) -> f64 {
        (self.drag * v + self.f_res1) * v + self.f_res0
    }

    /// The speed used in the P_d/v division: max(v, v_floor) [m/s].
    #[inline]
    pub fn guarded_speed(&self, v: f64) -> f64 {
        v.max(self.v_floor)
    }

    /// Forward dynamics (Eqn. 6): acceleration [m/s²] at speed `v` [m/s] under the
    /// power demand before transmission loss `p_d` \[W].
    #[inline]
    pub fn accel(&self, v: f64, p_d: f64) -> f64 {
        let eta = if p_d >= 0.0 {
            self.eta_t
        } else {
            self.inv_eta_t
        };
        (p_d * eta / self.guarded_speed(v) - self.resistance(v)) * self.inv_mass
    }

    /// Inverse dynamics: the power demand P_d = (m a + F_res(v))·max(v, v_floor) / η_t^k \[W]
    /// that yields acceleration `a` [m/s²] at speed `v` [m/s]; k from the sign of the result.
    #[inline]
    pub fn inverse_power(&self, v: f64, a: f64) -> f64 {
        let wheel = (self.mass * a + self.resistance(v)) * self.guarded_speed(v);
        if wheel >= 0.0 {
            wheel * self.inv_eta_t
        } else {
            wheel * self.eta_t
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::config::Phev;
    use crate::vehicle::Powertrain;

    fn pt() -> Powertrain {
        Powertrain::new(&Phev::default(), 0.1).unwrap()
    }

    #[test]
    fn resistance_hand_values() {
        let pt = pt();
        // 0.39·29² + (5.32e-3 + 4.81e-5·29)·1587.6·9.81 = 327.99 + 104.580 = 432.570 N.
        assert!((pt.resistance(29.0) - 432.570).abs() < 1e-3);
        // At rest only μ m g = 5.32e-3 · 15 574.356 = 82.856 N.
        assert!((pt.resistance(0.0) - 82.8556).abs() < 1e-3);
    }

    #[test]
    fn cruise_power_at_29() {
        // 432.570 N · 29 m/s / 0.96 = 13 067.2 W.
        let p = pt().inverse_power(29.0, 0.0);
        assert!((p - 13_067.2).abs() < 0.1, "{p}");
        assert!(pt().accel(29.0, p).abs() < 1e-12);
    }

    #[test]
    fn full_power_at_25() {
        // (99 730·0.96/25 − 345.330)/1587.6 = 2.19470 m/s².
        let pt = pt();
        let (_, p_max) = pt.p_d_range();
        let a = pt.accel(25.0, p_max);
        assert!((a - 2.19470).abs() < 1e-4, "{a}");
    }

    #[test]
    fn braking_uses_inverse_efficiency() {
        let pt = pt();
        // P_d = −50 kW at 20 m/s: wheel power −50 000/0.96 = −52 083.3 W → −2 604.17 N.
        let f_res = pt.resistance(20.0);
        let want = (-50_000.0 / 0.96 / 20.0 - f_res) / 1587.6;
        assert!((pt.accel(20.0, -50_000.0) - want).abs() < 1e-12);
        // The inverse of a deceleration is below the wheel power by η_t.
        let p = pt.inverse_power(20.0, -3.0);
        assert!((p - (1587.6 * -3.0 + f_res) * 20.0 * 0.96).abs() < 1e-9);
    }

    #[test]
    fn round_trip_including_standstill() {
        let pt = pt();
        for &v in &[0.0, 0.05, 0.1, 3.0, 17.0, 40.0] {
            for &a in &[-4.5, -1.0, 0.0, 0.7, 2.6] {
                let back = pt.accel(v, pt.inverse_power(v, a));
                assert!((back - a).abs() < 1e-9, "v {v} a {a}: {back}");
            }
        }
    }

    #[test]
    fn speed_guard_keeps_standstill_finite() {
        let pt = pt();
        let a = pt.accel(0.0, 10_000.0);
        assert!(a.is_finite() && a > 0.0);
        // 10 000·0.96/0.1 m/s = 96 000 N; (96 000 − 82.856)/1587.6.
        assert!((a - (96_000.0 - pt.resistance(0.0)) / 1587.6).abs() < 1e-9);
    }
}
