//! Table II of the paper (docs/MODEL.md §8): per-episode statistics summed in a
//! [`Tally`], then turned into rates and means with 95 % confidence
//! intervals ([`super::intervals`]): rates (saturation, collision, stop,
//! success, truncation, merge-behind, merge-ahead-of-p1) with the Wilson
//! interval, means (energy costs, jerk, return, length) with the normal one;
//! and [`METRICS`], the one list of the reported metrics.
//!
//! Every rate has the number of finished episodes as denominator; an episode
//! that never reaches d = 0 counts as neither merging behind nor ahead.

use super::intervals::{wilson95, MeanAcc};
use crate::env::{EpisodeStats, Outcome};
use crate::Approach;
use serde::{Deserialize, Serialize};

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
    /// Saturated steps and the sums of their demanded and limited accelerations.
    pub saturated_steps: u64,
    pub sat_accel_demand_sum: f64,
    pub sat_accel_limited_sum: f64,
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
        self.saturated_steps += s.saturated_steps as u64;
        self.sat_accel_demand_sum += s.sat_accel_demand_sum;
        self.sat_accel_limited_sum += s.sat_accel_limited_sum;
        self.cost_fuel.add(s.cost_fuel);
        self.cost_elec.add(s.cost_elec);
        self.cost.add(s.cost());
        self.jerk.add(s.mean_abs_jerk);
        self.ret.add(s.ret);
        self.steps.add(s.steps as f64);
    }
}

/// The 95 % intervals of every metric of [`Table`], same names.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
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
    /// Mean demanded acceleration over all saturated steps [m/s²] (0 without any).
    pub saturated_accel_demand_mps2: f64,
    /// Mean acceleration the limited powertrain gives in those steps [m/s²]
    /// (the achieved one unless `phev.limits = false`; 0 without any).
    pub saturated_accel_limited_mps2: f64,
    /// Counts behind the rates (they add up to `episodes`).
    pub counts: Counts,
    pub ci95: Ci95,
}

/// Episode counts by outcome.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Counts {
    pub collision: u64,
    pub stop: u64,
    pub success: u64,
    pub truncated: u64,
    pub saturated: u64,
    pub merge_behind: u64,
    pub merge_ahead_p1: u64,
    /// Power-limit saturated steps, over all episodes.
    pub saturated_steps: u64,
}

impl Table {
    /// Rates and means of `t`, after `env_steps` environment steps.
    pub fn new(t: &Tally, env_steps: u64) -> Self {
        let n = t.episodes;
        let rate = |k: u64| k as f64 / n.max(1) as f64;
        let w = |k: u64| wilson95(k, n);
        let per_step = |sum: f64| sum / t.saturated_steps.max(1) as f64;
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
            saturated_accel_demand_mps2: per_step(t.sat_accel_demand_sum),
            saturated_accel_limited_mps2: per_step(t.sat_accel_limited_sum),
            counts: Counts {
                collision: t.collision,
                stop: t.stop,
                success: t.success,
                truncated: t.truncated,
                saturated: t.saturated,
                merge_behind: t.merge_behind,
                merge_ahead_p1: t.merge_ahead_p1,
                saturated_steps: t.saturated_steps,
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

/// How a metric is aggregated and shown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A count (episodes, steps): no interval.
    Count,
    /// A rate in [0, 1], shown in %, with a Wilson interval.
    Rate,
    /// A mean over episodes, with a normal interval.
    Mean,
}

/// One metric of an evaluation: where it lives in [`Table`] and in
/// `eval.json`, how it is named in tables, and the paper's figure.
#[derive(Debug, Clone, Copy)]
pub struct Metric {
    /// Key in `eval.json` and in the reports' JSON.
    pub key: &'static str,
    /// Label in `eval`'s table.
    pub label: &'static str,
    /// Short column heading in the markdown reports.
    pub heading: &'static str,
    pub kind: Kind,
    /// The paper's Table II figure for co-opt, seq-power and seq-accel
    /// (docs/MODEL.md §8), for orientation only.
    pub paper: Option<[f64; 3]>,
    /// The metric's value in a table.
    pub value: fn(&Table) -> f64,
    /// Its 95 % interval (none for counts).
    pub ci: Option<fn(&Ci95) -> [f64; 2]>,
    /// For a rate: the episode count behind it.
    pub count: Option<fn(&Counts) -> u64>,
}

impl Metric {
    /// A rate in [0, 1] (shown in %).
    pub fn is_rate(&self) -> bool {
        self.kind == Kind::Rate
    }

    /// The paper's figure under `approach`, if the paper gives one.
    pub fn paper_figure(&self, approach: Approach) -> Option<f64> {
        let i = Approach::ALL.iter().position(|&a| a == approach)?;
        self.paper.map(|p| p[i])
    }
}

/// Every metric of an evaluation, in the order of the reports: counts,
/// the Table II rates, costs and jerk, then the other means.
pub const METRICS: [Metric; 17] = [
    Metric {
        key: "episodes",
        label: "episodes",
        heading: "episodes",
        kind: Kind::Count,
        paper: None,
        value: |t| t.episodes as f64,
        ci: None,
        count: None,
    },
    Metric {
        key: "saturation_rate",
        label: "power-limit saturation",
        heading: "saturation",
        kind: Kind::Rate,
        paper: Some([0.0, 0.0, 0.25]),
        value: |t| t.saturation_rate,
        ci: Some(|c| c.saturation_rate),
        count: Some(|c| c.saturated),
    },
    Metric {
        key: "collision_rate",
        label: "collision",
        heading: "collision",
        kind: Kind::Rate,
        paper: Some([0.0, 0.0, 0.0008]),
        value: |t| t.collision_rate,
        ci: Some(|c| c.collision_rate),
        count: Some(|c| c.collision),
    },
    Metric {
        key: "stop_rate",
        label: "stop",
        heading: "stop",
        kind: Kind::Rate,
        paper: None,
        value: |t| t.stop_rate,
        ci: Some(|c| c.stop_rate),
        count: Some(|c| c.stop),
    },
    Metric {
        key: "success_rate",
        label: "success",
        heading: "success",
        kind: Kind::Rate,
        paper: None,
        value: |t| t.success_rate,
        ci: Some(|c| c.success_rate),
        count: Some(|c| c.success),
    },
    Metric {
        key: "truncated_rate",
        label: "truncated (30 s)",
        heading: "truncated",
        kind: Kind::Rate,
        paper: None,
        value: |t| t.truncated_rate,
        ci: Some(|c| c.truncated_rate),
        count: Some(|c| c.truncated),
    },
    Metric {
        key: "cost_fuel_usd",
        label: "fuel cost [USD/episode]",
        heading: "fuel [USD]",
        kind: Kind::Mean,
        paper: Some([0.013, 0.010, 0.009]),
        value: |t| t.cost_fuel_usd,
        ci: Some(|c| c.cost_fuel_usd),
        count: None,
    },
    Metric {
        key: "cost_electricity_usd",
        label: "electricity cost [USD/episode]",
        heading: "electricity [USD]",
        kind: Kind::Mean,
        paper: Some([-0.002, 0.002, 0.002]),
        value: |t| t.cost_electricity_usd,
        ci: Some(|c| c.cost_electricity_usd),
        count: None,
    },
    Metric {
        key: "cost_combined_usd",
        label: "combined cost [USD/episode]",
        heading: "cost [USD]",
        kind: Kind::Mean,
        paper: Some([0.011, 0.012, 0.011]),
        value: |t| t.cost_combined_usd,
        ci: Some(|c| c.cost_combined_usd),
        count: None,
    },
    Metric {
        key: "avg_jerk",
        label: "average |jerk| [m/s³]",
        heading: "jerk [m/s³]",
        kind: Kind::Mean,
        paper: Some([1.0, 0.9, 0.8]),
        value: |t| t.avg_jerk,
        ci: Some(|c| c.avg_jerk),
        count: None,
    },
    Metric {
        key: "merge_behind_rate",
        label: "merge behind initial f1",
        heading: "merge-behind",
        kind: Kind::Rate,
        paper: Some([0.075, 0.087, 0.069]),
        value: |t| t.merge_behind_rate,
        ci: Some(|c| c.merge_behind_rate),
        count: Some(|c| c.merge_behind),
    },
    Metric {
        key: "merge_ahead_p1_rate",
        label: "merge ahead of initial p1",
        heading: "merge-ahead-p1",
        kind: Kind::Rate,
        paper: None,
        value: |t| t.merge_ahead_p1_rate,
        ci: Some(|c| c.merge_ahead_p1_rate),
        count: Some(|c| c.merge_ahead_p1),
    },
    Metric {
        key: "mean_return",
        label: "undiscounted return",
        heading: "return",
        kind: Kind::Mean,
        paper: None,
        value: |t| t.mean_return,
        ci: Some(|c| c.mean_return),
        count: None,
    },
    Metric {
        key: "mean_episode_steps",
        label: "episode length [steps]",
        heading: "length [steps]",
        kind: Kind::Mean,
        paper: None,
        value: |t| t.mean_episode_steps,
        ci: Some(|c| c.mean_episode_steps),
        count: None,
    },
    Metric {
        key: "saturated_accel_demand_mps2",
        label: "demanded accel. in saturated steps [m/s²]",
        heading: "a_d saturated [m/s²]",
        kind: Kind::Mean,
        paper: None,
        value: |t| t.saturated_accel_demand_mps2,
        ci: None,
        count: None,
    },
    Metric {
        key: "saturated_accel_limited_mps2",
        label: "limited accel. in saturated steps [m/s²]",
        heading: "a limited [m/s²]",
        kind: Kind::Mean,
        paper: None,
        value: |t| t.saturated_accel_limited_mps2,
        ci: None,
        count: None,
    },
    Metric {
        key: "env_steps",
        label: "environment steps",
        heading: "env steps",
        kind: Kind::Count,
        paper: None,
        value: |t| t.env_steps as f64,
        ci: None,
        count: None,
    },
];

/// The metric of `key`.
pub fn metric(key: &str) -> Option<&'static Metric> {
    METRICS.iter().find(|m| m.key == key)
}

/// The paper's own Table II figure for `key` under `approach` (docs/MODEL.md §8), for
/// orientation only.
pub fn paper_figure(approach: Approach, key: &str) -> Option<f64> {
    metric(key)?.paper_figure(approach)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The catalogue reads every field of a table: a table whose fields
    /// are all different gives all different values, each the field of its key.
    #[test]
    fn metrics_read_the_field_of_their_key() {
        let mut tally = Tally::default();
        let json = serde_json::to_value(Table::new(&tally, 7)).unwrap();
        for m in &METRICS {
            assert!(json.get(m.key).is_some(), "{} is not a Table field", m.key);
        }
        let mut s = EpisodeStats::default();
        for k in 0..40u64 {
            s.outcome = [
                Outcome::Success,
                Outcome::Collision,
                Outcome::Stop,
                Outcome::Truncated,
            ][(k % 4) as usize];
            s.saturated_steps = (k % 3 == 0) as u32;
            s.merge_behind = k % 5 == 0;
            s.merge_ahead_p1 = k % 7 == 0;
            (s.cost_fuel, s.cost_elec, s.mean_abs_jerk) = (k as f64 * 0.1, 0.3, k as f64);
            s.ret = -(k as f64);
            s.steps = k as u32 + 1;
            tally.add(&s);
        }
        let t = Table::new(&tally, 1234);
        let json = serde_json::to_value(t).unwrap();
        for m in &METRICS {
            assert_eq!((m.value)(&t), json[m.key].as_f64().unwrap(), "{}", m.key);
            if let Some(ci) = m.ci {
                let want = json["ci95"][m.key].as_array().unwrap();
                assert_eq!(ci(&t.ci95)[0], want[0].as_f64().unwrap(), "{}", m.key);
            }
        }
        assert_eq!(
            paper_figure(Approach::SeqAccel, "saturation_rate"),
            Some(0.25)
        );
        assert_eq!(paper_figure(Approach::CoOpt, "stop_rate"), None);
    }
}
