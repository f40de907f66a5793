//! Battery of the 2015 Toyota Prius Plug-In as an internal-resistance circuit
//! (docs/MODEL.md §3, paper Section II-B): open-circuit voltage and internal
//! resistance as quadratics of SOC (Eqn. 5) and the SOC rate from battery power
//! (Eqn. 4), integrated with explicit Euler.
//!
//! Eqn. 4, dSOC/dt = −(V_oc − sqrt(V_oc² − 4 R_b P_b)) / (2 R_b Q_max), is evaluated
//! in the algebraically identical, cancellation-free form
//! dSOC/dt = −2 P_b / (Q_max · (V_oc + sqrt(V_oc² − 4 R_b P_b))),
//! so its sign is exactly the opposite of P_b's even for tiny P_b, and R_b
//! never divides. The sqrt argument is guarded at ≥ 0 (Config::validate already
//! ensures V_oc² ≥ 4 R_b P_b,max on SOC ∈ [0, 1]).

use super::Powertrain;

impl Powertrain {
    /// Open-circuit voltage V_oc = b₁ SOC² + b₂ SOC + b₃ (Eqn. 5) \[V].
    #[inline]
    pub fn open_circuit_voltage(&self, soc: f64) -> f64 {
        (self.b[0] * soc + self.b[1]) * soc + self.b[2]
    }

    /// Internal resistance R_b = c₁ SOC² + c₂ SOC + c₃ (Eqn. 5) \[Ω].
    #[inline]
    pub fn internal_resistance(&self, soc: f64) -> f64 {
        (self.c[0] * soc + self.c[1]) * soc + self.c[2]
    }

    /// Battery current I_b for a battery power P_b \[W] at `soc` \[A]
    /// (the smaller root of P_b = I_b V_oc − I_b² R_b; positive when discharging).
    #[inline]
    pub fn battery_current(&self, soc: f64, p_b: f64) -> f64 {
        let voc = self.open_circuit_voltage(soc);
        let rb = self.internal_resistance(soc);
        let root = (voc * voc - 4.0 * rb * p_b).max(0.0).sqrt();
        2.0 * p_b / (voc + root)
    }

    /// SOC rate dSOC/dt = −I_b/Q_max (Eqn. 4) [1/s] for a battery power P_b \[W].
    /// Negative when discharging (P_b > 0), positive when charging.
    #[inline]
    pub fn soc_rate(&self, soc: f64, p_b: f64) -> f64 {
        -self.battery_current(soc, p_b) * self.inv_q_max
    }

    /// SOC after one Euler step of `dt`, clamped to [0, 1] [-].
    #[inline]
    pub fn soc_next(&self, soc: f64, soc_rate: f64) -> f64 {
        (soc + soc_rate * self.dt).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use crate::config::Phev;
    use crate::vehicle::Powertrain;

    fn pt() -> Powertrain {
        Powertrain::new(&Phev::default(), 0.1).unwrap()
    }

    /// Eqn. 4 exactly as printed in the paper.
    fn soc_rate_textbook(soc: f64, p_b: f64) -> f64 {
        let voc = 16.57 * soc * soc + 13.87 * soc + 195.67;
        let rb = 0.2510 * soc * soc - 0.3446 * soc + 0.2049;
        -(voc - (voc * voc - 4.0 * rb * p_b).sqrt()) / (2.0 * rb * 77_400.0)
    }

    #[test]
    fn voltage_and_resistance_polynomials() {
        let pt = pt();
        assert!((pt.open_circuit_voltage(0.0) - 195.67).abs() < 1e-12);
        assert!((pt.open_circuit_voltage(1.0) - 226.11).abs() < 1e-9);
        // 16.57·0.25 + 13.87·0.5 + 195.67 = 206.7475 V.
        assert!((pt.open_circuit_voltage(0.5) - 206.7475).abs() < 1e-9);
        // 0.2510·0.25 − 0.3446·0.5 + 0.2049 = 0.09535 Ω.
        assert!((pt.internal_resistance(0.5) - 0.09535).abs() < 1e-12);
    }

    #[test]
    fn stable_form_equals_textbook_form() {
        let pt = pt();
        for &soc in &[0.0, 0.2, 0.5, 0.9, 1.0] {
            for &p_b in &[-30_000.0, -5_000.0, 300.0, 12_000.0, 30_000.0] {
                let a = pt.soc_rate(soc, p_b);
                let b = soc_rate_textbook(soc, p_b);
                assert!(
                    (a - b).abs() <= 1e-9 * b.abs(),
                    "soc {soc} P_b {p_b}: {a} vs {b}"
                );
            }
        }
    }

    #[test]
    fn hand_value_at_half_soc() {
        // SOC 0.5, P_b = 20 kW: V_oc = 206.7475 V, R_b = 0.09535 Ω,
        // I_b = (V − sqrt(V² − 4 R P))/(2R) = 101.4864 A, dSOC/dt = −I_b/77 400 = −1.311194e-3 /s.
        let pt = pt();
        assert!((pt.battery_current(0.5, 20_000.0) - 101.4864).abs() < 1e-3);
        let r = pt.soc_rate(0.5, 20_000.0);
        assert!((r + 1.311194e-3).abs() < 1e-8, "{r}");
    }

    #[test]
    fn sign_follows_battery_power() {
        let pt = pt();
        assert_eq!(pt.soc_rate(0.6, 0.0), 0.0);
        assert!(pt.soc_rate(0.6, 1e-9) < 0.0);
        assert!(pt.soc_rate(0.6, -1e-9) > 0.0);
    }

    #[test]
    fn euler_step_is_clamped() {
        let pt = pt();
        assert_eq!(pt.soc_next(0.0, -1.0), 0.0);
        assert_eq!(pt.soc_next(1.0, 1.0), 1.0);
        assert!((pt.soc_next(0.5, -1e-3) - 0.4999).abs() < 1e-15);
    }
}
