//! PHEV powertrain of the 2015 Toyota Prius Plug-In (docs/MODEL.md §3, paper Section II-A
//! and II-D): the derived constants of the whole vehicle model, the effective
//! motor-generator limits, battery power from motor-generator power (Eqn. 2),
//! fuel rate (Eqn. 3), energy cost per step (Eqn. 7) and the constraints (Eqn. 8).
//!
//! The power balance itself (Eqn. 1, P_d = P_eng + P_mg + P_fbk) is enforced by
//! the splits in [`super::energy_management`]; [`Powertrain::balance_error`]
//! checks it.
//!
//! Effective motor-generator range: the battery limits bound P_mg too, so
//! P_mg,max = min(P_m,max, (P_b,max − P_aux)·η_m) (26 730 W with the paper set) and
//! P_mg,min = max(P_g,min, (P_b,min − P_aux)/η_g) (−33 666.7 W).

use crate::config::{Config, Idm, Phev};
use crate::error::{Error, Result};

/// Joules per kilowatt-hour: converts k_e [USD/kWh] to USD/J.
pub const J_PER_KWH: f64 = 3.6e6;

/// The vehicle model with every derived constant precomputed (all `f64`, SI).
///
/// Built once from [`Phev`] and the time step; every method is pure and cheap.
#[derive(Clone, Debug)]
pub struct Powertrain {
    pub(crate) params: Phev,
    /// Time step Δt \[s].
    pub(crate) dt: f64,
    /// ½ρC_dA [kg/m].
    pub(crate) drag: f64,
    /// μ·m·g·cosθ + m·g·sinθ \[N] (speed-independent resistance).
    pub(crate) f_res0: f64,
    /// μ₂·m·g·cosθ [N·s/m] (speed-proportional rolling resistance).
    pub(crate) f_res1: f64,
    /// m \[kg].
    pub(crate) mass: f64,
    /// 1/m [1/kg].
    pub(crate) inv_mass: f64,
    /// η_t and 1/η_t [-].
    pub(crate) eta_t: f64,
    pub(crate) inv_eta_t: f64,
    /// Speed floor of the P_d/v division [m/s].
    pub(crate) v_floor: f64,
    /// 1/η_m and η_g [-].
    pub(crate) inv_eta_m: f64,
    pub(crate) eta_g: f64,
    /// Accessory power \[W].
    pub(crate) p_aux: f64,
    /// Effective motor-generator limits \[W].
    pub(crate) p_mg_max: f64,
    pub(crate) p_mg_min: f64,
    /// Engine and friction-brake limits \[W].
    pub(crate) p_eng_max: f64,
    pub(crate) p_brk_min: f64,
    /// Fuel-rate coefficients a₁ [kg/J], a₂ [kg/s].
    pub(crate) a1: f64,
    pub(crate) a2: f64,
    /// k_f·Δt [USD·s/kg]: fuel cost of one step per kg/s.
    pub(crate) fuel_cost_per_step: f64,
    /// k_e/(3.6e6·η_b·η_chr)·Δt [USD/W]: electricity cost of one step per W of P_b.
    pub(crate) elec_cost_per_step: f64,
    /// Battery polynomials and 1/Q_max.
    pub(crate) b: [f64; 3],
    pub(crate) c: [f64; 3],
    pub(crate) inv_q_max: f64,
    /// Seq-accel action range [m/s²].
    pub(crate) a_min: f64,
    pub(crate) a_max: f64,
}

impl Powertrain {
    /// Build from the PHEV parameters and the time step `dt` \[s]. The seq-accel
    /// acceleration range is `[−decel, accel]` of the default IDM, `[−4.5, 2.6]` m/s².
    ///
    /// Assumes `p` passed [`Config::validate`]; only `dt` is checked here. Never panics.
    pub fn new(p: &Phev, dt: f64) -> Result<Self> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::invalid("run.dt", dt, "(0, ∞) s".to_string()));
        }
        let idm = Idm::default();
        let mg = p.mass * p.g;
        let p_mg_max = p.p_m_max.min((p.p_b_max - p.p_aux) * p.eta_m);
        let p_mg_min = p.p_g_min.max((p.p_b_min - p.p_aux) / p.eta_g);
        Ok(Self {
            params: p.clone(),
            dt,
            drag: 0.5 * p.rho * p.c_d * p.area,
            f_res0: p.mu * mg * p.theta.cos() + mg * p.theta.sin(),
            f_res1: p.mu2 * mg * p.theta.cos(),
            mass: p.mass,
            inv_mass: 1.0 / p.mass,
            eta_t: p.eta_t,
            inv_eta_t: 1.0 / p.eta_t,
            v_floor: p.v_floor,
            inv_eta_m: 1.0 / p.eta_m,
            eta_g: p.eta_g,
            p_aux: p.p_aux,
            p_mg_max,
            p_mg_min,
            p_eng_max: p.p_eng_max,
            p_brk_min: p.p_brk_min,
            a1: p.a1,
            a2: p.a2,
            fuel_cost_per_step: p.k_f * dt,
            elec_cost_per_step: p.k_e / J_PER_KWH / (p.eta_b * p.eta_chr) * dt,
            b: [p.b1, p.b2, p.b3],
            c: [p.c1, p.c2, p.c3],
            inv_q_max: 1.0 / p.q_max,
            a_min: -idm.decel,
            a_max: idm.accel,
        })
    }

    /// Build from a validated config: `phev`, `run.dt`, and the seq-accel range
    /// `[−idm.decel, idm.accel]`.
    pub fn from_config(cfg: &Config) -> Result<Self> {
        Self::new(&cfg.phev, cfg.run.dt)?.with_accel_range(-cfg.idm.decel, cfg.idm.accel)
    }

    /// Replace the seq-accel acceleration range `[a_min, a_max]` [m/s²]
    /// (requires a_min < 0 < a_max, both finite).
    pub fn with_accel_range(mut self, a_min: f64, a_max: f64) -> Result<Self> {
        if !(a_min.is_finite() && a_min < 0.0) {
            return Err(Error::invalid("a_min", a_min, "(−∞, 0) m/s²".to_string()));
        }
        if !(a_max.is_finite() && a_max > 0.0) {
            return Err(Error::invalid("a_max", a_max, "(0, ∞) m/s²".to_string()));
        }
        self.a_min = a_min;
        self.a_max = a_max;
        Ok(self)
    }

    /// The parameters this model was built from.
    pub fn params(&self) -> &Phev {
        &self.params
    }

    /// Time step Δt \[s].
    #[inline]
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Effective maximum motor-generator power min(P_m,max, (P_b,max − P_aux)·η_m) \[W].
    #[inline]
    pub fn p_mg_max(&self) -> f64 {
        self.p_mg_max
    }

    /// Effective minimum motor-generator power max(P_g,min, (P_b,min − P_aux)/η_g) \[W].
    #[inline]
    pub fn p_mg_min(&self) -> f64 {
        self.p_mg_min
    }

    /// Co-opt range of the combined power P_cb: [P_mg,min + P_brk,min, P_mg,max] \[W].
    #[inline]
    pub fn p_cb_range(&self) -> (f64, f64) {
        (self.p_mg_min + self.p_brk_min, self.p_mg_max)
    }

    /// Range of the power demand P_d (seq-power action, seq-accel clip):
    /// [P_mg,min + P_brk,min, P_eng,max + P_mg,max] \[W].
    #[inline]
    pub fn p_d_range(&self) -> (f64, f64) {
        (
            self.p_mg_min + self.p_brk_min,
            self.p_eng_max + self.p_mg_max,
        )
    }

    /// Engine power range [0, P_eng,max] \[W].
    #[inline]
    pub fn p_eng_range(&self) -> (f64, f64) {
        (0.0, self.p_eng_max)
    }

    /// Seq-accel acceleration range [a_min, a_max] [m/s²].
    #[inline]
    pub fn accel_range(&self) -> (f64, f64) {
        (self.a_min, self.a_max)
    }

    /// Battery power from motor-generator power (Eqn. 2) \[W]:
    /// P_b = P_mg/η_m + P_aux for P_mg ≥ 0, P_b = P_mg·η_g + P_aux for P_mg < 0.
    #[inline]
    pub fn battery_power(&self, p_mg: f64) -> f64 {
        if p_mg >= 0.0 {
            p_mg * self.inv_eta_m + self.p_aux
        } else {
            p_mg * self.eta_g + self.p_aux
        }
    }

    /// Engine fuel rate (Eqn. 3) [kg/s]: a₁·P_eng + a₂ when P_eng > 0, else 0.
    #[inline]
    pub fn fuel_rate(&self, p_eng: f64) -> f64 {
        if p_eng > 0.0 {
            self.a1 * p_eng + self.a2
        } else {
            0.0
        }
    }

    /// Fuel cost of one step k_f·ṁ_f·Δt \[USD] for a fuel rate [kg/s].
    #[inline]
    pub fn cost_fuel(&self, fuel_rate: f64) -> f64 {
        self.fuel_cost_per_step * fuel_rate
    }

    /// Electricity cost of one step k_e·P_b/(η_b η_chr)·Δt \[USD] for a battery
    /// power \[W]; negative when the battery is charged.
    #[inline]
    pub fn cost_elec(&self, p_b: f64) -> f64 {
        self.elec_cost_per_step * p_b
    }

    /// Energy cost of one step at (P_eng, P_b) (Eqn. 7) \[USD].
    #[inline]
    pub fn cost(&self, p_eng: f64, p_b: f64) -> f64 {
        self.cost_fuel(self.fuel_rate(p_eng)) + self.cost_elec(p_b)
    }

    /// c_max: cost of one step at P_eng,max and P_b,max \[USD] (≈ 5.59e-4 with the paper set).
    pub fn c_max(&self) -> f64 {
        self.cost(self.p_eng_max, self.params.p_b_max)
    }

    /// |P_d − (P_eng + P_mg + P_fbk)| of a split \[W] (Eqn. 1 residual).
    #[inline]
    pub fn balance_error(split: &super::Split) -> f64 {
        (split.p_d - (split.p_eng + split.p_mg + split.p_fbk)).abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt() -> Powertrain {
        Powertrain::new(&Phev::default(), 0.1).unwrap()
    }

    #[test]
    fn effective_limits_are_battery_bound() {
        let pt = pt();
        // (30 000 − 300)·0.9 = 26 730 < 60 000; (−30 000 − 300)/0.9 = −33 666.67 > −42 000.
        assert!((pt.p_mg_max() - 26_730.0).abs() < 1e-9);
        assert!((pt.p_mg_min() + 33_666.666_666_7).abs() < 1e-6);
        let (lo, hi) = pt.p_d_range();
        assert!((lo + 183_666.666_666_7).abs() < 1e-6 && (hi - 99_730.0).abs() < 1e-9);
        let (lo, hi) = pt.p_cb_range();
        assert!((lo + 183_666.666_666_7).abs() < 1e-6 && (hi - 26_730.0).abs() < 1e-9);
    }

    #[test]
    fn battery_power_hits_battery_limits_at_effective_mg_limits() {
        let pt = pt();
        assert!((pt.battery_power(pt.p_mg_max()) - 30_000.0).abs() < 1e-6);
        assert!((pt.battery_power(pt.p_mg_min()) + 30_000.0).abs() < 1e-6);
        assert_eq!(pt.battery_power(0.0), 300.0);
        // 9 000 W motoring: 9 000/0.9 + 300 = 10 300 W; −9 000 W generating: −8 100 + 300.
        assert!((pt.battery_power(9_000.0) - 10_300.0).abs() < 1e-9);
        assert!((pt.battery_power(-9_000.0) + 7_800.0).abs() < 1e-9);
    }

    #[test]
    fn fuel_rate_is_zero_when_engine_off() {
        let pt = pt();
        assert_eq!(pt.fuel_rate(0.0), 0.0);
        assert_eq!(pt.fuel_rate(-5.0), 0.0);
        // 6.315e-8 kg/J · 50 kW = 3.1575e-3 kg/s.
        assert!((pt.fuel_rate(50_000.0) - 3.1575e-3).abs() < 1e-12);
    }

    #[test]
    fn c_max_matches_hand_value() {
        // (0.93·6.315e-8·73 000 + 0.13/3.6e6·30 000/(0.97·0.86))·0.1 = 5.5859e-4 USD.
        let c = pt().c_max();
        assert!((c - 5.5859e-4).abs() < 1e-8, "{c}");
    }

    #[test]
    fn electricity_cost_is_negative_when_charging() {
        let pt = pt();
        assert!(pt.cost_elec(-1_000.0) < 0.0);
        // 0.13 USD/kWh = 3.6111e-8 USD/J; /(0.97·0.86) · 1 kW · 0.1 s.
        let want = 0.13 / 3.6e6 / (0.97 * 0.86) * 1_000.0 * 0.1;
        assert!((pt.cost_elec(1_000.0) - want).abs() < 1e-15);
    }

    #[test]
    fn bad_dt_and_accel_range_are_errors() {
        assert!(Powertrain::new(&Phev::default(), 0.0).is_err());
        assert!(Powertrain::new(&Phev::default(), f64::NAN).is_err());
        assert!(pt().with_accel_range(1.0, 2.6).is_err());
        assert!(pt().with_accel_range(-4.5, f64::INFINITY).is_err());
        let cfg = Config::default();
        let p = Powertrain::from_config(&cfg).unwrap();
        assert_eq!(p.accel_range(), (-4.5, 2.6));
    }
}
