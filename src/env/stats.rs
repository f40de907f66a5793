//! Per-episode statistics for the paper's Table II (docs/MODEL.md §8) and the
//! per-step record of an episode trace (docs/MODEL.md §9).
//!
//! Accumulated per environment as float sums with a step count, finished
//! into an [`EpisodeStats`] when the episode ends. Both convert losslessly
//! to and from fixed lists of words (f64 bits) for snapshots.

use super::reward::{Outcome, Terms, TERM_WORDS};
use crate::snapshot::bool_of;

/// Words per [`EpisodeAcc`] in a snapshot.
pub const ACC_WORDS: usize = 13 + TERM_WORDS;
/// Words per [`EpisodeStats`] in a snapshot.
pub const STATS_WORDS: usize = 16 + TERM_WORDS;
/// The same in snapshots of format 1 (no saturated-step accelerations).
pub const ACC_WORDS_V1: usize = 11 + TERM_WORDS;
pub const STATS_WORDS_V1: usize = 14 + TERM_WORDS;

fn terms_at(w: &[u64]) -> Terms {
    Terms::from_words(std::array::from_fn(|k| w[k]))
}

/// `head` followed by the words of `terms` (the snapshot layout: terms last).
fn concat_terms<const H: usize, const N: usize>(head: [u64; H], terms: &Terms) -> [u64; N] {
    let mut out = [0; N];
    out[..H].copy_from_slice(&head);
    out[H..].copy_from_slice(&terms.to_words());
    out
}

/// Running sums of the current episode of one environment.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeAcc {
    pub steps: u32,
    pub ret: f64,
    pub terms: Terms,
    pub cost_fuel: f64,
    pub cost_elec: f64,
    pub abs_jerk_sum: f64,
    pub saturated_steps: u32,
    /// Sums over the saturated steps (see [`EpisodeStats::sat_accel_demand_sum`]).
    pub sat_accel_demand_sum: f64,
    pub sat_accel_limited_sum: f64,
    pub init_speed: f64,
    pub init_soc: f64,
    /// Set when the merging vehicle first reaches d ≥ 0.
    pub reached_merge: bool,
    pub merge_behind: bool,
    pub merge_ahead_p1: bool,
}

impl EpisodeAcc {
    /// Add one step; `saturated` carries a saturated step's demanded and
    /// limited accelerations [m/s²].
    #[inline]
    pub fn add(
        &mut self,
        terms: &Terms,
        cost_fuel: f64,
        cost_elec: f64,
        jerk: f64,
        saturated: Option<(f64, f64)>,
    ) {
        self.steps += 1;
        self.ret += terms.total();
        self.terms.merge += terms.merge;
        self.terms.braking += terms.braking;
        self.terms.gap += terms.gap;
        self.terms.jerk += terms.jerk;
        self.terms.energy += terms.energy;
        self.terms.terminal += terms.terminal;
        self.cost_fuel += cost_fuel;
        self.cost_elec += cost_elec;
        self.abs_jerk_sum += jerk.abs();
        if let Some((demand, limited)) = saturated {
            self.saturated_steps += 1;
            self.sat_accel_demand_sum += demand;
            self.sat_accel_limited_sum += limited;
        }
    }

    /// Lossless words for a snapshot.
    pub fn to_words(&self) -> [u64; ACC_WORDS] {
        let EpisodeAcc {
            steps,
            ret,
            terms,
            cost_fuel,
            cost_elec,
            abs_jerk_sum,
            saturated_steps,
            sat_accel_demand_sum,
            sat_accel_limited_sum,
            init_speed,
            init_soc,
            reached_merge,
            merge_behind,
            merge_ahead_p1,
        } = *self;
        let head = [
            steps as u64,
            ret.to_bits(),
            cost_fuel.to_bits(),
            cost_elec.to_bits(),
            abs_jerk_sum.to_bits(),
            saturated_steps as u64,
            init_speed.to_bits(),
            init_soc.to_bits(),
            reached_merge as u64,
            merge_behind as u64,
            merge_ahead_p1 as u64,
            sat_accel_demand_sum.to_bits(),
            sat_accel_limited_sum.to_bits(),
        ];
        concat_terms(head, &terms)
    }

    /// Inverse of [`to_words`](Self::to_words), also of format 1's
    /// [`ACC_WORDS_V1`] words (saturated sums 0); `None` when corrupt.
    pub fn from_words(w: &[u64]) -> Option<Self> {
        let v1 = match w.len() {
            ACC_WORDS => false,
            ACC_WORDS_V1 => true,
            _ => return None,
        };
        let f = |k: usize| f64::from_bits(w[k]);
        let sums = |k: usize| if v1 { 0.0 } else { f(k) };
        Some(Self {
            steps: u32::try_from(w[0]).ok()?,
            ret: f(1),
            cost_fuel: f(2),
            cost_elec: f(3),
            abs_jerk_sum: f(4),
            saturated_steps: u32::try_from(w[5]).ok()?,
            init_speed: f(6),
            init_soc: f(7),
            reached_merge: bool_of(w[8])?,
            merge_behind: bool_of(w[9])?,
            merge_ahead_p1: bool_of(w[10])?,
            sat_accel_demand_sum: sums(11),
            sat_accel_limited_sum: sums(12),
            terms: terms_at(&w[if v1 { 11 } else { 13 }..]),
        })
    }

    /// The finished episode.
    pub fn finish(&self, env: usize, outcome: Outcome, final_soc: f64) -> EpisodeStats {
        EpisodeStats {
            env,
            steps: self.steps,
            ret: self.ret,
            terms: self.terms,
            cost_fuel: self.cost_fuel,
            cost_elec: self.cost_elec,
            mean_abs_jerk: self.abs_jerk_sum / self.steps.max(1) as f64,
            saturated_steps: self.saturated_steps,
            sat_accel_demand_sum: self.sat_accel_demand_sum,
            sat_accel_limited_sum: self.sat_accel_limited_sum,
            outcome,
            reached_merge: self.reached_merge,
            merge_behind: self.merge_behind,
            merge_ahead_p1: self.merge_ahead_p1,
            init_speed: self.init_speed,
            init_soc: self.init_soc,
            final_soc,
        }
    }
}

/// One finished episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EpisodeStats {
    /// Environment index.
    pub env: usize,
    pub steps: u32,
    /// Undiscounted episodic reward.
    pub ret: f64,
    /// Sum of each reward term over the episode.
    pub terms: Terms,
    /// Fuel cost \[USD].
    pub cost_fuel: f64,
    /// Electricity cost \[USD] (negative when regeneration dominates).
    pub cost_elec: f64,
    /// Mean |jerk| over the episode's steps [m/s³].
    pub mean_abs_jerk: f64,
    /// Steps whose demand hit the power limits (seq-accel).
    pub saturated_steps: u32,
    /// Sum over the saturated steps of the demanded acceleration a_d [m/s²].
    pub sat_accel_demand_sum: f64,
    /// Sum over the saturated steps of the acceleration the limited
    /// powertrain gives (the achieved one unless `phev.limits = false`) [m/s²].
    pub sat_accel_limited_sum: f64,
    pub outcome: Outcome,
    /// The merging vehicle reached the merge point (d ≥ 0).
    pub reached_merge: bool,
    /// At d = 0, the initial first follower f1 was ahead of the merging vehicle.
    pub merge_behind: bool,
    /// At d = 0, the initial first preceding vehicle p1 was behind it.
    pub merge_ahead_p1: bool,
    pub init_speed: f64,
    pub init_soc: f64,
    pub final_soc: f64,
}

impl EpisodeStats {
    /// Combined energy cost \[USD].
    pub fn cost(&self) -> f64 {
        self.cost_fuel + self.cost_elec
    }

    /// Lossless words for a snapshot.
    pub fn to_words(&self) -> [u64; STATS_WORDS] {
        let EpisodeStats {
            env,
            steps,
            ret,
            terms,
            cost_fuel,
            cost_elec,
            mean_abs_jerk,
            saturated_steps,
            sat_accel_demand_sum,
            sat_accel_limited_sum,
            outcome,
            reached_merge,
            merge_behind,
            merge_ahead_p1,
            init_speed,
            init_soc,
            final_soc,
        } = *self;
        let head = [
            env as u64,
            steps as u64,
            ret.to_bits(),
            cost_fuel.to_bits(),
            cost_elec.to_bits(),
            mean_abs_jerk.to_bits(),
            saturated_steps as u64,
            outcome.code(),
            reached_merge as u64,
            merge_behind as u64,
            merge_ahead_p1 as u64,
            init_speed.to_bits(),
            init_soc.to_bits(),
            final_soc.to_bits(),
            sat_accel_demand_sum.to_bits(),
            sat_accel_limited_sum.to_bits(),
        ];
        concat_terms(head, &terms)
    }

    /// Inverse of [`to_words`](Self::to_words), also of format 1's
    /// [`STATS_WORDS_V1`] words (saturated sums 0); `None` when corrupt.
    pub fn from_words(w: &[u64]) -> Option<Self> {
        let v1 = match w.len() {
            STATS_WORDS => false,
            STATS_WORDS_V1 => true,
            _ => return None,
        };
        let f = |k: usize| f64::from_bits(w[k]);
        let sums = |k: usize| if v1 { 0.0 } else { f(k) };
        Some(Self {
            env: usize::try_from(w[0]).ok()?,
            steps: u32::try_from(w[1]).ok()?,
            ret: f(2),
            cost_fuel: f(3),
            cost_elec: f(4),
            mean_abs_jerk: f(5),
            saturated_steps: u32::try_from(w[6]).ok()?,
            outcome: Outcome::from_code(w[7])?,
            reached_merge: bool_of(w[8])?,
            merge_behind: bool_of(w[9])?,
            merge_ahead_p1: bool_of(w[10])?,
            init_speed: f(11),
            init_soc: f(12),
            final_soc: f(13),
            sat_accel_demand_sum: sums(14),
            sat_accel_limited_sum: sums(15),
            terms: terms_at(&w[if v1 { 14 } else { 16 }..]),
        })
    }
}

/// Everything about one merge step of one environment (trace row, docs/MODEL.md §9).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepInfo {
    /// Step index within the episode (1 = first step).
    pub step: u32,
    pub d: f64,
    pub v: f64,
    pub a: f64,
    pub jerk: f64,
    pub p_d: f64,
    pub p_eng: f64,
    pub p_mg: f64,
    pub p_fbk: f64,
    pub p_b: f64,
    pub soc: f64,
    pub cost_fuel: f64,
    pub cost_elec: f64,
    pub saturated: bool,
    /// The demanded acceleration a_d (seq-accel; NaN otherwise) [m/s²].
    pub a_demand: f64,
    /// (d, v) of p2, p1, f1, f2 as observed after the step.
    pub neighbours: [(f64, f64); 4],
    pub terms: Terms,
    pub outcome: Option<Outcome>,
}
