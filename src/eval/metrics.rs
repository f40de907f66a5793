//! Table II of the paper (docs/MODEL.md §8): per-episode statistics summed in a
//! [`Tally`], then turned into rates and means with 95 % confidence
//! intervals.
//!
//! * rates (saturation, collision, stop, success, truncation, merge-behind,
//!   merge-ahead-of-p1) use the Wilson score interval,
//!   (p̂ + z²/2n ± z·sqrt(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n), z = 1.96;
//! * means (energy costs, jerk, return, length) use the normal interval
//!   mean ± 1.96·s/√n with the sample standard deviation s (Welford sums,
//!   accumulated in a fixed order, so the report is deterministic).
//!
//! Every rate has the number of finished episodes as denominator; an episode
//! that never reaches d = 0 counts as neither merging behind nor ahead.

use crate::env::{EpisodeStats, Outcome};
use crate::Approach;
use serde::Serialize;

/// z of a two-sided 95 % interval.
pub const Z95: f64 = 1.96;

/// Welford running mean and variance of one per-episode quantity.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MeanAcc {
    pub n: u64,
    pub mean: f64,
    m2: f64,
}

impl MeanAcc {
    /// Add one sample.
    pub fn add(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }

    /// Sample standard deviation (0 for fewer than two samples).
    pub fn std(&self) -> f64 {
        if self.n < 2 {
            0.0
        } else {
            (self.m2 / (self.n - 1) as f64).sqrt()
        }
    }

    /// Normal 95 % interval of the mean.
    pub fn ci95(&self) -> [f64; 2] {
        let h = Z95 * self.std() / (self.n.max(1) as f64).sqrt();
        [self.mean - h, self.mean + h]
    }
}

/// Wilson score 95 % interval of `k` successes in `n` trials (clamped to
/// [0, 1] and widened by rounding error so that it always holds k/n).
pub fn wilson95(k: u64, n: u64) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p) = (n as f64, k as f64 / n as f64);
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    [
        (centre - half).clamp(0.0, 1.0).min(p),
        (centre + half).clamp(0.0, 1.0).max(p),
    ]
}

/// Counts and sums over finished episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    pub episodes: u64,
    pub saturated: u64,
    pub collision: u64,
    pub stop: u64,
    pub success: u64,
    pub truncated: u64,
    pub merge_behind: u64,
    pub merge_ahead_p1: u64,
    pub cost_fuel: MeanAcc,
    pub cost_elec: MeanAcc,
    pub cost: MeanAcc,
    pub jerk: MeanAcc,
    pub ret: MeanAcc,
    pub steps: MeanAcc,
}

impl Tally {
    /// Add one finished episode.
    pub fn add(&mut self, s: &EpisodeStats) {
        self.episodes += 1;
        self.saturated += (s.saturated_steps > 0) as u64;
        match s.outcome {
            Outcome::Collision => self.collision += 1,
            Outcome::Stop => self.stop += 1,
            Outcome::Success => self.success += 1,
            Outcome::Truncated => self.truncated += 1,
            Outcome::Running => debug_assert!(false, "a finished episode is not running"),
        }
        self.merge_behind += s.merge_behind as u64;
        self.merge_ahead_p1 += s.merge_ahead_p1 as u64;
        self.cost_fuel.add(s.cost_fuel);
        self.cost_elec.add(s.cost_elec);
        self.cost.add(s.cost());
        self.jerk.add(s.mean_abs_jerk);
        self.ret.add(s.ret);
        self.steps.add(s.steps as f64);
    }
}

/// The 95 % intervals of every metric of [`Table`], same names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Ci95 {
    pub saturation_rate: [f64; 2],
    pub collision_rate: [f64; 2],
    pub stop_rate: [f64; 2],
    pub success_rate: [f64; 2],
    pub truncated_rate: [f64; 2],
    pub cost_fuel_usd: [f64; 2],
    pub cost_electricity_usd: [f64; 2],
    pub cost_combined_usd: [f64; 2],
    pub avg_jerk: [f64; 2],
    pub merge_behind_rate: [f64; 2],
    pub merge_ahead_p1_rate: [f64; 2],
    pub mean_return: [f64; 2],
    pub mean_episode_steps: [f64; 2],
}

/// Table II of one evaluation (rates in [0, 1], costs in USD per episode,
/// jerk in m/s³).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Table {
    pub episodes: u64,
    pub env_steps: u64,
    pub saturation_rate: f64,
    pub collision_rate: f64,
    pub stop_rate: f64,
    pub success_rate: f64,
    pub truncated_rate: f64,
    pub cost_fuel_usd: f64,
    pub cost_electricity_usd: f64,
    pub cost_combined_usd: f64,
    pub avg_jerk: f64,
    pub merge_behind_rate: f64,
    pub merge_ahead_p1_rate: f64,
    pub mean_return: f64,
    pub mean_episode_steps: f64,
    /// Counts behind the rates (they add up to `episodes`).
    pub counts: Counts,
    pub ci95: Ci95,
}

/// Episode counts by outcome.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Counts {
    pub collision: u64,
    pub stop: u64,
    pub success: u64,
    pub truncated: u64,
    pub saturated: u64,
    pub merge_behind: u64,
    pub merge_ahead_p1: u64,
}

impl Table {
    /// Rates and means of `t`, after `env_steps` environment steps.
    pub fn new(t: &Tally, env_steps: u64) -> Self {
        let n = t.episodes;
        let rate = |k: u64| k as f64 / n.max(1) as f64;
        let w = |k: u64| wilson95(k, n);
        Table {
            episodes: n,
            env_steps,
            saturation_rate: rate(t.saturated),
            collision_rate: rate(t.collision),
            stop_rate: rate(t.stop),
            success_rate: rate(t.success),
            truncated_rate: rate(t.truncated),
            cost_fuel_usd: t.cost_fuel.mean,
            cost_electricity_usd: t.cost_elec.mean,
            cost_combined_usd: t.cost.mean,
            avg_jerk: t.jerk.mean,
            merge_behind_rate: rate(t.merge_behind),
            merge_ahead_p1_rate: rate(t.merge_ahead_p1),
            mean_return: t.ret.mean,
            mean_episode_steps: t.steps.mean,
            counts: Counts {
                collision: t.collision,
                stop: t.stop,
                success: t.success,
                truncated: t.truncated,
                saturated: t.saturated,
                merge_behind: t.merge_behind,
                merge_ahead_p1: t.merge_ahead_p1,
            },
            ci95: Ci95 {
                saturation_rate: w(t.saturated),
                collision_rate: w(t.collision),
                stop_rate: w(t.stop),
                success_rate: w(t.success),
                truncated_rate: w(t.truncated),
                cost_fuel_usd: t.cost_fuel.ci95(),
                cost_electricity_usd: t.cost_elec.ci95(),
                cost_combined_usd: t.cost.ci95(),
                avg_jerk: t.jerk.ci95(),
                merge_behind_rate: w(t.merge_behind),
                merge_ahead_p1_rate: w(t.merge_ahead_p1),
                mean_return: t.ret.ci95(),
                mean_episode_steps: t.steps.ci95(),
            },
        }
    }
}

/// One row of the metric listing: JSON key, label, kind, value, interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub key: &'static str,
    pub label: &'static str,
    /// A rate in [0, 1] (shown in %) rather than a mean.
    pub is_rate: bool,
    pub value: f64,
    pub ci: [f64; 2],
}

impl Table {
    /// The metrics in Table II order.
    pub fn rows(&self) -> Vec<Row> {
        let c = &self.ci95;
        let r = |key, label, is_rate, value, ci| Row {
            key,
            label,
            is_rate,
            value,
            ci,
        };
        vec![
            r(
                "saturation_rate",
                "power-limit saturation",
                true,
                self.saturation_rate,
                c.saturation_rate,
            ),
            r(
                "collision_rate",
                "collision",
                true,
                self.collision_rate,
                c.collision_rate,
            ),
            r("stop_rate", "stop", true, self.stop_rate, c.stop_rate),
            r(
                "success_rate",
                "success",
                true,
                self.success_rate,
                c.success_rate,
            ),
            r(
                "truncated_rate",
                "truncated (30 s)",
                true,
                self.truncated_rate,
                c.truncated_rate,
            ),
            r(
                "cost_fuel_usd",
                "fuel cost [USD/episode]",
                false,
                self.cost_fuel_usd,
                c.cost_fuel_usd,
            ),
            r(
                "cost_electricity_usd",
                "electricity cost [USD/episode]",
                false,
                self.cost_electricity_usd,
                c.cost_electricity_usd,
            ),
            r(
                "cost_combined_usd",
                "combined cost [USD/episode]",
                false,
                self.cost_combined_usd,
                c.cost_combined_usd,
            ),
            r(
                "avg_jerk",
                "average |jerk| [m/s³]",
                false,
                self.avg_jerk,
                c.avg_jerk,
            ),
            r(
                "merge_behind_rate",
                "merge behind initial f1",
                true,
                self.merge_behind_rate,
                c.merge_behind_rate,
            ),
            r(
                "merge_ahead_p1_rate",
                "merge ahead of initial p1",
                true,
                self.merge_ahead_p1_rate,
                c.merge_ahead_p1_rate,
            ),
            r(
                "mean_return",
                "undiscounted return",
                false,
                self.mean_return,
                c.mean_return,
            ),
            r(
                "mean_episode_steps",
                "episode length [steps]",
                false,
                self.mean_episode_steps,
                c.mean_episode_steps,
            ),
        ]
    }
}

/// The paper's own Table II figure for `key` under `approach` (docs/MODEL.md §8), for
/// orientation only.
pub fn paper_figure(approach: Approach, key: &str) -> Option<f64> {
    // (saturation, collision, combined, fuel, electricity, jerk, merge-behind)
    let p = match approach {
        Approach::CoOpt => [0.0, 0.0, 0.011, 0.013, -0.002, 1.0, 0.075],
        Approach::SeqPower => [0.0, 0.0, 0.012, 0.010, 0.002, 0.9, 0.087],
        Approach::SeqAccel => [0.25, 0.0008, 0.011, 0.009, 0.002, 0.8, 0.069],
    };
    let i = match key {
        "saturation_rate" => 0,
        "collision_rate" => 1,
        "cost_combined_usd" => 2,
        "cost_fuel_usd" => 3,
        "cost_electricity_usd" => 4,
        "avg_jerk" => 5,
        "merge_behind_rate" => 6,
        _ => return None,
    };
    Some(p[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_known_values() {
        // 0 of 10: [0, 0.2775]; 5 of 10: [0.2366, 0.7634] (Wilson 1927 formula).
        let [lo, hi] = wilson95(0, 10);
        assert_eq!(lo, 0.0);
        assert!((hi - 0.2775).abs() < 1e-4, "{hi}");
        let [lo, hi] = wilson95(5, 10);
        assert!((lo - 0.2366).abs() < 1e-4 && (hi - 0.7634).abs() < 1e-4);
        let [lo, hi] = wilson95(10, 10);
        assert!(hi == 1.0 && lo < 1.0);
    }

    #[test]
    fn welford_matches_two_pass() {
        let xs = [1.0, 2.5, -3.0, 4.0, 0.5];
        let mut m = MeanAcc::default();
        xs.iter().for_each(|&x| m.add(x));
        let mean = xs.iter().sum::<f64>() / 5.0;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0;
        assert!((m.mean - mean).abs() < 1e-12 && (m.std() - var.sqrt()).abs() < 1e-12);
        let [lo, hi] = m.ci95();
        assert!((hi - lo - 2.0 * 1.96 * var.sqrt() / 5f64.sqrt()).abs() < 1e-12);
    }
}
