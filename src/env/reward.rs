//! Per-step reward as named terms × typed weights (docs/MODEL.md §6, paper
//! Eqns. 10–14 and 16–17).
//!
//! * r_m = −w_m (λ + |v_p1 − v|/Δv_max) once d ≥ 0, λ = |dd_p1 − dd_f1|/(dd_p1 + dd_f1);
//! * r_b = −w_b |a_f1|/a_norm when a_f1 < 0;
//! * r_j = −w_j (|j| − j₀)/(j_max − j₀) when |j| > j₀, j_max = (a_max − a_min)/Δt;
//! * energy: co-opt −w_c c/c_max; seq-power −w_c P_d/max(|P_g,min + P_brk,min|,
//!   P_m,max + P_eng,max); seq-accel −w_c a_d/a_norm;
//! * terminal: r_stop, r_collision, r_success;
//! * near miss (not in the paper; off when `reward.w_gap` = 0):
//!   r_g = −w_g Σ_{x ∈ {p1, f1}} clamp((s_m − s_x)/(s_m − s_c), 0, 1) once d ≥ d_g,
//!   with s_x the bumper-to-bumper gap to x (the collision rule's gap), s_c the
//!   collision gap and s_m the margin: a dense signal at the boundary that the
//!   terminal −1 marks only by rare events (see `docs/DESIGN.md`).

use super::observation::Neighbours;
use crate::config::{Approach, Config};

/// Reward constants derived once from the config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardParams {
    pub w_m: f64,
    pub w_b: f64,
    pub w_j: f64,
    pub w_c: f64,
    pub dv_max: f64,
    pub a_norm: f64,
    pub jerk_comfort: f64,
    pub jerk_max: f64,
    /// Normaliser of the energy term for the approach (c_max, power or a_norm).
    pub energy_norm: f64,
    pub approach: Approach,
    pub length: f64,
    pub r_stop: f64,
    pub r_collision: f64,
    pub r_success: f64,
    pub w_gap: f64,
    pub gap_margin: f64,
    pub gap_zone_d: f64,
    pub collision_gap: f64,
}

impl RewardParams {
    /// `c_max` is the powertrain's maximum cost per step \[USD].
    pub fn new(cfg: &Config, c_max: f64) -> Self {
        let r = &cfg.reward;
        let p = &cfg.phev;
        let approach = cfg.run.approach;
        let energy_norm = match approach {
            // c_max = 0 only when every cost is 0 (prices and fuel rates
            // are ≥ 0): the term is then 0, not 0/0.
            Approach::CoOpt if c_max > 0.0 => c_max,
            Approach::CoOpt => f64::INFINITY,
            Approach::SeqPower => (p.p_g_min + p.p_brk_min).abs().max(p.p_m_max + p.p_eng_max),
            Approach::SeqAccel => r.a_norm,
        };
        Self {
            w_m: r.w_m,
            w_b: r.w_b,
            w_j: r.w_j,
            w_c: r.w_c,
            dv_max: r.dv_max,
            a_norm: r.a_norm,
            jerk_comfort: r.jerk_comfort,
            jerk_max: (cfg.idm.accel + r.a_norm) / cfg.run.dt,
            energy_norm,
            approach,
            length: cfg.geometry.vehicle_length,
            r_stop: r.r_stop,
            r_collision: r.r_collision,
            r_success: r.r_success,
            w_gap: r.w_gap,
            gap_margin: r.gap_margin,
            gap_zone_d: r.gap_zone_d,
            collision_gap: r.collision_gap,
        }
    }
}

/// Words per [`Terms`] in a snapshot.
pub const TERM_WORDS: usize = 6;

/// The reward terms of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Terms {
    pub merge: f64,
    pub braking: f64,
    /// Near-miss term (zero unless `reward.w_gap` > 0).
    pub gap: f64,
    pub jerk: f64,
    pub energy: f64,
    pub terminal: f64,
}

impl Terms {
    /// Sum of the terms.
    #[inline]
    pub fn total(&self) -> f64 {
        self.merge + self.braking + self.gap + self.jerk + self.energy + self.terminal
    }

    /// The six terms as f64 bits (snapshots).
    pub fn to_words(&self) -> [u64; TERM_WORDS] {
        let Terms {
            merge,
            braking,
            gap,
            jerk,
            energy,
            terminal,
        } = *self;
        [merge, braking, gap, jerk, energy, terminal].map(f64::to_bits)
    }

    /// Inverse of [`to_words`](Self::to_words).
    pub fn from_words(w: [u64; TERM_WORDS]) -> Self {
        let [merge, braking, gap, jerk, energy, terminal] = w.map(f64::from_bits);
        Terms {
            merge,
            braking,
            gap,
            jerk,
            energy,
            terminal,
        }
    }
}

/// How an episode ended (if it did) in this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Outcome {
    #[default]
    Running,
    Collision,
    Stop,
    Success,
    Truncated,
}

impl Outcome {
    /// Every outcome, in the order of its snapshot code.
    pub const ALL: [Outcome; 5] = [
        Outcome::Running,
        Outcome::Collision,
        Outcome::Stop,
        Outcome::Success,
        Outcome::Truncated,
    ];
    /// Snapshot code (index in [`ALL`](Self::ALL)).
    pub fn code(self) -> u64 {
        Self::ALL.iter().position(|&o| o == self).expect("listed") as u64
    }
    /// Inverse of [`code`](Self::code); `None` for an unknown code.
    pub fn from_code(c: u64) -> Option<Self> {
        Self::ALL.get(usize::try_from(c).ok()?).copied()
    }
}

/// What the energy term needs from the powertrain step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyInput {
    /// Energy cost of the step \[USD].
    pub cost: f64,
    /// Applied power demand \[W].
    pub p_d: f64,
    /// Acceleration demand [m/s²] (seq-accel only).
    pub a_d: f64,
}

/// Reward of one step at the post-step state: position `d`, speed `v`,
/// neighbours `nb`, jerk `jerk` [m/s³], energy input and outcome.
#[inline(always)]
pub fn step_reward(
    p: &RewardParams,
    d: f64,
    v: f64,
    nb: &Neighbours,
    jerk: f64,
    e: EnergyInput,
    outcome: Outcome,
) -> Terms {
    let (dd_p1, dd_f1) = nb.gaps(d, p.length);
    let merge = if d >= 0.0 {
        let sum = dd_p1 + dd_f1;
        let lambda = if sum > 0.0 {
            ((dd_p1 - dd_f1).abs() / sum).min(1.0)
        } else {
            1.0
        };
        -p.w_m * (lambda + (nb.p1.v - v).abs() / p.dv_max)
    } else {
        0.0
    };
    let braking = if nb.f1.a < 0.0 {
        -p.w_b * nb.f1.a.abs() / p.a_norm
    } else {
        0.0
    };
    let gap = if p.w_gap > 0.0 && d >= p.gap_zone_d {
        let near = |s: f64| ((p.gap_margin - s) / (p.gap_margin - p.collision_gap)).clamp(0.0, 1.0);
        -p.w_gap * (near(dd_p1) + near(dd_f1))
    } else {
        0.0
    };
    let jerk = if jerk.abs() > p.jerk_comfort {
        -p.w_j * (jerk.abs() - p.jerk_comfort) / (p.jerk_max - p.jerk_comfort)
    } else {
        0.0
    };
    let energy = -p.w_c
        * match p.approach {
            Approach::CoOpt => e.cost,
            Approach::SeqPower => e.p_d,
            Approach::SeqAccel => e.a_d,
        }
        / p.energy_norm;
    let terminal = match outcome {
        Outcome::Collision => p.r_collision,
        Outcome::Stop => p.r_stop,
        Outcome::Success => p.r_success,
        Outcome::Running | Outcome::Truncated => 0.0,
    };
    Terms {
        merge,
        braking,
        gap,
        jerk,
        energy,
        terminal,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::observation::Neighbour;

    /// A running step at 25 m/s on the ramp (d = −50 m), no jerk, the
    /// neighbours far and steady: the scene of the energy-term tests.
    fn cruising(p: &RewardParams, e: EnergyInput) -> Terms {
        step_reward(
            p,
            -50.0,
            25.0,
            &nb(40.0, 25.0, -90.0, 0.0),
            0.0,
            e,
            Outcome::Running,
        )
    }

    fn nb(p1d: f64, p1v: f64, f1d: f64, f1a: f64) -> Neighbours {
        let n = |d, v, a| Neighbour {
            d,
            v,
            a,
            id: Some(0),
        };
        Neighbours {
            p2: n(p1d + 50.0, 25.0, 0.0),
            p1: n(p1d, p1v, 0.0),
            f1: n(f1d, 25.0, f1a),
            f2: n(f1d - 50.0, 25.0, 0.0),
        }
    }

    #[test]
    fn hand_computed_terms() {
        let cfg = Config::default();
        let p = RewardParams::new(&cfg, 5.59e-4);
        let e = EnergyInput {
            cost: 5.59e-4,
            p_d: 0.0,
            a_d: 0.0,
        };
        // Midway between p1 (at 30) and f1 (at −20) at d = 5: dd_p1 = 20, dd_f1 = 20.
        let t = step_reward(
            &p,
            5.0,
            25.0,
            &nb(30.0, 25.0, -20.0, 0.0),
            0.0,
            e,
            Outcome::Running,
        );
        assert!(t.merge.abs() < 1e-15);
        assert!((t.energy + 0.005).abs() < 1e-12);
        // Off-centre, slower than p1, follower braking at −2.25, jerk 37.
        let t = step_reward(
            &p,
            5.0,
            20.0,
            &nb(40.0, 25.0, -20.0, -2.25),
            37.0,
            e,
            Outcome::Collision,
        );
        let lambda: f64 = (30.0 - 20.0) / 50.0;
        assert!((t.merge + 0.015 * (lambda + 1.0)).abs() < 1e-12);
        assert!((t.braking + 0.015 * 0.5).abs() < 1e-12);
        assert!((t.jerk + 0.1 * 0.5).abs() < 1e-12);
        assert_eq!(t.terminal, -1.0);
        // Before the merge point no merge term; comfortable jerk costs nothing.
        let t = step_reward(
            &p,
            -5.0,
            20.0,
            &nb(40.0, 25.0, -20.0, 1.0),
            2.9,
            e,
            Outcome::Success,
        );
        assert_eq!(
            (t.merge, t.braking, t.jerk, t.terminal),
            (0.0, 0.0, 0.0, 1.0)
        );
    }

    #[test]
    fn near_miss_term() {
        let mut cfg = Config::default();
        let e = EnergyInput {
            cost: 0.0,
            p_d: 0.0,
            a_d: 0.0,
        };
        let at = |p: &RewardParams, d: f64, p1d: f64, f1d: f64| {
            step_reward(
                p,
                d,
                25.0,
                &nb(p1d, 25.0, f1d, 0.0),
                0.0,
                e,
                Outcome::Running,
            )
        };
        // Off (w_gap = 0, the paper's reward): nothing, however close.
        cfg.reward.w_gap = 0.0;
        let off = RewardParams::new(&cfg, 5.59e-4);
        assert_eq!(at(&off, -10.0, -4.0, -16.0).gap, 0.0);
        cfg.reward.w_gap = 0.1;
        cfg.reward.gap_margin = 7.5;
        cfg.reward.gap_zone_d = -15.0;
        let p = RewardParams::new(&cfg, 5.59e-4);
        // Upstream of the zone: nothing.
        assert_eq!(at(&p, -20.0, -14.0, -26.0).gap, 0.0);
        // In the zone: gap to p1 5 m → half the margin band; f1 10 m behind → nothing.
        let t = at(&p, -10.0, 0.0, -25.0);
        assert!((t.gap + 0.05).abs() < 1e-15, "{}", t.gap);
        assert!((t.total() - t.gap - t.energy).abs() < 1e-15);
        // Gaps at or below the collision gap count fully, once per neighbour.
        let t = at(&p, 5.0, 11.0, -2.5);
        assert!((t.gap + 0.2).abs() < 1e-15, "{}", t.gap);
    }

    #[test]
    fn free_energy_gives_a_zero_energy_term_not_nan() {
        // k_f = k_e = 0: c_max and every cost are 0.
        for w_c in [1.0, 0.0] {
            let mut cfg = Config::default();
            cfg.reward.w_c = w_c;
            let p = RewardParams::new(&cfg, 0.0);
            let e = EnergyInput {
                cost: 0.0,
                p_d: 5e4,
                a_d: 1.0,
            };
            let t = cruising(&p, e);
            assert_eq!(t.energy, 0.0, "w_c {w_c}");
            assert!(t.total().is_finite());
        }
    }

    #[test]
    fn sequential_energy_terms() {
        let mut cfg = Config::default();
        cfg.run.approach = Approach::SeqPower;
        let p = RewardParams::new(&cfg, 5.59e-4);
        assert_eq!(p.energy_norm, 192_000.0);
        let e = EnergyInput {
            cost: 0.0,
            p_d: 96_000.0,
            a_d: 0.0,
        };
        let t = cruising(&p, e);
        assert!((t.energy + 0.0025).abs() < 1e-12);
        cfg.run.approach = Approach::SeqAccel;
        let p = RewardParams::new(&cfg, 5.59e-4);
        let e = EnergyInput {
            cost: 0.0,
            p_d: 0.0,
            a_d: -2.25,
        };
        let t = cruising(&p, e);
        assert!((t.energy - 0.0025).abs() < 1e-12);
    }
}
