//! The merging vehicle: control-oriented model of a 2015 Toyota Prius Plug-In
//! (docs/MODEL.md §3, paper Section II, Eqns. 1–8) and the three approaches that
//! turn a policy action into a power split (docs/MODEL.md §4, paper Eqns. 10, 16, 18).
//!
//! Everything is built once into a [`Powertrain`] of derived `f64` constants;
//! the per-vehicle functions are pure, `#[inline]`, allocation-free and cannot
//! fail (inputs are clamped to their physical ranges, never rejected).
//!
//! | file | model |
//! |---|---|
//! | [`powertrain`] | derived constants, effective limits, P_b(P_mg) (Eqn. 2), fuel rate (Eqn. 3), cost (Eqn. 7), constraints (Eqn. 8) |
//! | [`battery`] | V_oc(SOC), R_b(SOC) (Eqn. 5), SOC rate (Eqn. 4) |
//! | [`dynamics`] | resistance, forward (P_d → a) and inverse (a → P_d) longitudinal dynamics (Eqn. 6) |
//! | [`energy_management`] | co-opt split (Eqn. 10), blended charge-depleting, action maps, one step, batches |
//! | `coopt_x4` | the co-opt step of four rows at once, bit for bit the scalar one (the batches' fast path) |
//!
//! Construction: [`Powertrain::new`]`(phev, dt)` uses the seq-accel
//! acceleration range `[−4.5, 2.6]` m/s² of the default [`crate::config::Idm`]
//! (`[−decel, accel]`); [`Powertrain::from_config`] takes it from the config's
//! `idm` section, and [`Powertrain::with_accel_range`] sets it explicitly.

pub mod battery;
mod coopt_x4;
pub mod dynamics;
pub mod energy_management;
pub mod powertrain;

pub use powertrain::Powertrain;

/// A physical demand for one step, as given by `batchsim vehicle` or by a
/// baseline controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Demand {
    /// Acceleration demand a_d [m/s²]: inverse dynamics, then blended CD (as seq-accel).
    /// Not clipped to the seq-accel action range; only the resulting power is clipped
    /// (and then the step is `saturated`).
    Accel(f64),
    /// Power demand P_d \[W]: blended CD (as seq-power). Clipped to
    /// [`Powertrain::p_d_range`]; a clipped demand marks the step `saturated`.
    Power(f64),
    /// Co-opt split: engine power P_eng \[W] and combined motor-generator + friction
    /// brake power P_cb \[W], each clamped to its range.
    Split {
        /// Engine power \[W].
        p_eng: f64,
        /// Combined motor-generator and friction-brake power \[W].
        p_cb: f64,
    },
}

/// A power split satisfying the power balance P_d = P_eng + P_mg + P_fbk (Eqn. 1)
/// and every limit of Eqn. 8.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Split {
    /// Power demand before transmission loss P_d \[W].
    pub p_d: f64,
    /// Engine power P_eng ∈ [0, P_eng,max] \[W].
    pub p_eng: f64,
    /// Motor-generator combined power P_mg ∈ [P_mg,min, P_mg,max] \[W].
    pub p_mg: f64,
    /// Friction brake power P_fbk ∈ [P_brk,min, 0] \[W].
    pub p_fbk: f64,
    /// Battery power P_b ∈ [P_b,min, P_b,max] \[W], including P_aux.
    pub p_b: f64,
}

/// Everything one vehicle step produces (the caller applies
/// `v_new = max(0, v + accel·dt)` and stores `soc_new`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PowerStep {
    /// The power split actually applied.
    pub split: Split,
    /// Achieved acceleration [m/s²]: forward dynamics of `split.p_d` at the current speed.
    pub accel: f64,
    /// Fuel rate ṁ_f [kg/s].
    pub fuel_rate: f64,
    /// SOC rate dSOC/dt [1/s].
    pub soc_rate: f64,
    /// SOC after one Euler step, clamped to [0, 1] [-].
    pub soc_new: f64,
    /// Fuel cost of the step k_f·ṁ_f·Δt \[USD].
    pub cost_fuel: f64,
    /// Electricity cost of the step k_e·P_b/(η_b η_chr)·Δt \[USD]; negative when regenerating.
    pub cost_elec: f64,
    /// True when the demand had to be clipped to the power range (seq-accel
    /// power-limit saturation; also a `Demand::Power` outside its range).
    pub saturated: bool,
    /// The acceleration demand a_d [m/s²]; NaN unless the demand was an acceleration.
    pub accel_demand: f64,
}

impl PowerStep {
    /// Total energy cost of the step \[USD].
    #[inline]
    pub fn cost(&self) -> f64 {
        self.cost_fuel + self.cost_elec
    }
}
