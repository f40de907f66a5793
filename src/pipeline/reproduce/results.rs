//! The study's tables (docs/MODEL.md §8): the finished runs read back, the
//! policies chosen by each selection rule (`super::selection`), and Table II
//! per study and rule —
//! the mean and 95 % interval across training seeds of every metric, the
//! rates pooled over all test episodes with their Wilson intervals, the
//! paper's figures, and each approach's combined cost and jerk relative to
//! seq-power's, paired by seed.

use super::executor::without_limits;
use super::findings::{self, FindingSet};
use super::selection::{choose, Chosen, Selection};
use super::ReproduceOptions;
use crate::error::Result;
use crate::eval::intervals::{critical_95, wilson95};
use crate::eval::metrics::{Kind, Table, METRICS};
use crate::pipeline::evaluate::{read_eval_named, EvalRecord};
use crate::pipeline::TrainRecord;
use crate::report::provenance::{cpu_name, today};
use crate::sweep::plan::RunSpec;
use crate::{Approach, Config};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One finished run of the study.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub approach: Approach,
    pub seed: u64,
    pub w_gap: f64,
    pub dir: PathBuf,
    pub best: EvalRecord,
    pub last: EvalRecord,
    pub nolimits_best: Option<EvalRecord>,
    pub nolimits_last: Option<EvalRecord>,
    /// The final policy's validation: (episodes, collisions + stops, mean return).
    pub last_validation: Option<(u64, u64, f64)>,
    pub train_wall_s: f64,
}

/// The whole report (`report.json`; `REPORT.md` renders it).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReproReport {
    pub command: String,
    pub date: String,
    pub cpu: String,
    /// Wall time of the invocation that wrote the report \[s] (with shards,
    /// the runs of the others are not in it).
    pub wall_s: f64,
    /// Training wall time summed over the runs \[s].
    pub runs_wall_s: f64,
    pub protocol: Protocol,
    /// How verdicts are reached (docs of [`findings`]).
    pub verdict_rule: Vec<String>,
    pub studies: Vec<StudyReport>,
    /// What could not be drawn or found, and why.
    pub notes: Vec<String>,
}

/// What was run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Protocol {
    pub approaches: Vec<String>,
    pub seeds: u64,
    pub train_steps: u64,
    pub eval_steps: u64,
    /// Test seed of training seed k: `eval_seed + k`.
    pub eval_seed: u64,
    pub eval_envs: usize,
    /// Validation of every run: every `run.validate_every` environment
    /// steps, on `run.validate_episodes` episodes.
    pub validate_every: u64,
    pub validate_episodes: u64,
}

/// One reward's study.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyReport {
    pub label: String,
    pub w_gap: f64,
    pub reward: String,
    pub tables: Vec<SelectionTable>,
    pub no_limits: Vec<NoLimitsRow>,
    pub findings: Vec<FindingSet>,
    /// Figure files relative to the output folder, with captions.
    pub figures: Vec<(String, String)>,
}

/// Table II of one study under one selection rule.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SelectionTable {
    pub selection: Selection,
    pub rows: Vec<ApproachRow>,
}

/// One approach's line of a table.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ApproachRow {
    pub approach: String,
    /// The seeds whose policies the row holds (for the paper's rule, the
    /// chosen seed of each pair).
    pub seeds: Vec<u64>,
    /// Test episodes, all seeds together.
    pub episodes: u64,
    pub metrics: Vec<MetricRow>,
    /// Combined cost and jerk relative to seq-power's, in %, paired by seed.
    pub cost_vs_seq_power_pct: Option<Estimate>,
    pub jerk_vs_seq_power_pct: Option<Estimate>,
}

/// One metric of a row.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MetricRow {
    pub key: String,
    /// Each selected policy's value, in `seeds` order.
    pub per_seed: Vec<f64>,
    /// Mean across seeds and its Student-t 95 % interval (n ≥ 2).
    pub across_seeds: Estimate,
    /// For a rate: the count over all test episodes and its Wilson interval.
    pub pooled: Option<Pooled>,
    pub paper: Option<f64>,
}

/// A mean across seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    pub n: usize,
    pub mean: f64,
    /// Student-t 95 % interval of the mean; none below two seeds.
    pub ci95: Option<[f64; 2]>,
}

impl Estimate {
    /// The mean of `xs` with its t interval.
    pub fn of(xs: &[f64]) -> Self {
        let n = xs.len();
        let mean = xs.iter().sum::<f64>() / n.max(1) as f64;
        let ci95 = (n >= 2).then(|| {
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            let h = critical_95(n) * (var / n as f64).sqrt();
            [mean - h, mean + h]
        });
        Self { n, mean, ci95 }
    }
}

/// A rate over pooled episodes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pooled {
    pub count: u64,
    pub episodes: u64,
    pub rate: f64,
    pub wilson95: [f64; 2],
}

impl Pooled {
    pub fn of(count: u64, episodes: u64) -> Self {
        Self {
            count,
            episodes,
            rate: count as f64 / episodes.max(1) as f64,
            wilson95: wilson95(count, episodes),
        }
    }
}

/// Seq-accel's policies tested with the power limits lifted.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NoLimitsRow {
    pub selection: Selection,
    pub seeds: Vec<u64>,
    pub collisions: Pooled,
    /// Episodes with a step whose demand exceeds the real limits.
    pub would_saturate: Pooled,
    /// The same policies with the limits, for comparison.
    pub collisions_with_limits: Pooled,
    /// Mean demanded and limited acceleration over those steps [m/s²].
    pub accel_demand_mps2: f64,
    pub accel_limited_mps2: f64,
}

/// The last row of a run's `validation.csv` (the final policy's validation).
fn last_validation(dir: &Path) -> Option<(u64, u64, f64)> {
    let text = std::fs::read_to_string(dir.join("validation.csv")).ok()?;
    let last = text
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .last()?;
    let f: Vec<&str> = last.split(',').collect();
    let num = |k: usize| f.get(k)?.trim().parse::<f64>().ok();
    Some((num(1)? as u64, (num(2)? + num(3)?) as u64, num(6)?))
}

/// Read every run of the study back.
pub fn read_runs(runs: &[RunSpec], out: &Path) -> Result<Vec<RunResult>> {
    runs.iter()
        .map(|spec| {
            let dir = out.join(&spec.id);
            let opt = |name: &str| {
                let p = dir.join(format!("{name}.json"));
                p.is_file().then(|| read_eval_named(&dir, name)).transpose()
            };
            let train: TrainRecord = crate::fsio::read_json(&dir.join("train.json"))?;
            Ok(RunResult {
                approach: spec.approach,
                seed: spec.seed,
                w_gap: spec.config.reward.w_gap,
                best: read_eval_named(&dir, "eval")?,
                last: read_eval_named(&dir, "eval-final")?,
                nolimits_best: opt("eval-nolimits")?,
                nolimits_last: opt("eval-final-nolimits")?,
                last_validation: last_validation(&dir),
                train_wall_s: train.wall_s,
                dir,
            })
        })
        .collect()
}

/// The row of `chosen` policies of `approach`, without the relative columns.
fn row(approach: Approach, chosen: &[Chosen<'_>]) -> ApproachRow {
    let episodes = chosen.iter().map(|c| c.table.episodes).sum();
    let metrics = METRICS
        .iter()
        .filter(|m| m.key != "env_steps")
        .map(|m| {
            let per_seed: Vec<f64> = chosen.iter().map(|c| (m.value)(c.table)).collect();
            let pooled = m.count.map(|count| {
                Pooled::of(
                    chosen.iter().map(|c| count(&c.table.counts)).sum(),
                    episodes,
                )
            });
            let mut across_seeds = Estimate::of(&per_seed);
            if m.kind == Kind::Rate {
                // A rate's interval cannot leave [0, 1].
                across_seeds.ci95 = across_seeds.ci95.map(|[lo, hi]| [lo.max(0.0), hi.min(1.0)]);
            }
            MetricRow {
                key: m.key.into(),
                across_seeds,
                per_seed,
                pooled,
                paper: m.paper_figure(approach),
            }
        })
        .collect();
    ApproachRow {
        approach: approach.name().into(),
        seeds: chosen.iter().map(|c| c.seed).collect(),
        episodes,
        metrics,
        cost_vs_seq_power_pct: None,
        jerk_vs_seq_power_pct: None,
    }
}

/// `(x_a / x_b − 1)·100` paired by key, over the keys both have.
pub fn relative_pct(a: &[Chosen<'_>], b: &[Chosen<'_>], value: fn(&Table) -> f64) -> Estimate {
    let diffs: Vec<f64> = a
        .iter()
        .filter_map(|ca| {
            let cb = b.iter().find(|cb| cb.key == ca.key)?;
            Some(100.0 * (value(ca.table) / value(cb.table) - 1.0))
        })
        .collect();
    Estimate::of(&diffs)
}

/// Collect the finished study into its report (figures are added later).
pub fn collect(
    base: &Config,
    opts: &ReproduceOptions,
    runs: &[RunSpec],
    out: &Path,
) -> Result<ReproReport> {
    let results = read_runs(runs, out)?;
    without_limits(&{
        let mut c = base.clone();
        c.run.approach = Approach::SeqAccel;
        c
    })?;
    let studies = super::study_rewards(base)
        .into_iter()
        .map(|w| study(&results, w, &opts.approaches))
        .collect();
    Ok(ReproReport {
        command: opts.command.clone(),
        date: today(),
        cpu: cpu_name(),
        wall_s: 0.0,
        runs_wall_s: results.iter().map(|r| r.train_wall_s).sum(),
        protocol: Protocol {
            approaches: opts.approaches.iter().map(|a| a.name().into()).collect(),
            seeds: opts.seeds,
            train_steps: opts.steps,
            eval_steps: opts.eval_steps,
            eval_seed: opts.eval_seed,
            eval_envs: super::EVAL_ENVS,
            validate_every: base.run.validate_every,
            validate_episodes: base.run.validate_episodes,
        },
        verdict_rule: findings::RULE.iter().map(|s| s.to_string()).collect(),
        studies,
        notes: Vec::new(),
    })
}

fn study(results: &[RunResult], w_gap: f64, approaches: &[Approach]) -> StudyReport {
    let of = |a: Approach| -> Vec<&RunResult> {
        results
            .iter()
            .filter(|r| r.approach == a && r.w_gap == w_gap)
            .collect()
    };
    let mut tables = Vec::new();
    let mut no_limits = Vec::new();
    let mut findings = Vec::new();
    for sel in Selection::ALL {
        let chosen: Vec<(Approach, Vec<Chosen<'_>>)> = approaches
            .iter()
            .map(|&a| (a, choose(&of(a), sel)))
            .collect();
        let sp = chosen.iter().find(|(a, _)| *a == Approach::SeqPower);
        let rows = chosen
            .iter()
            .map(|(a, c)| {
                let mut r = row(*a, c);
                if let Some((_, sp)) = sp {
                    r.cost_vs_seq_power_pct = Some(relative_pct(c, sp, |t| t.cost_combined_usd));
                    r.jerk_vs_seq_power_pct = Some(relative_pct(c, sp, |t| t.avg_jerk));
                }
                r
            })
            .collect();
        if let Some((_, sa)) = chosen.iter().find(|(a, _)| *a == Approach::SeqAccel) {
            no_limits.extend(no_limits_row(sel, sa));
        }
        findings.push(findings::check(sel, &chosen));
        tables.push(SelectionTable {
            selection: sel,
            rows,
        });
    }
    StudyReport {
        label: if w_gap == 0.0 {
            "the paper's reward".into()
        } else {
            format!("the default reward (near-miss term w_gap = {w_gap})")
        },
        w_gap,
        reward: if w_gap == 0.0 {
            "the paper's reward exactly (reward.w_gap = 0: no near-miss term)".into()
        } else {
            format!(
                "the default reward: the paper's plus the near-miss term (reward.w_gap = {w_gap}, \
                 docs/MODEL.md §6)"
            )
        },
        tables,
        no_limits,
        findings,
        figures: Vec::new(),
    }
}

fn no_limits_row(sel: Selection, chosen: &[Chosen<'_>]) -> Option<NoLimitsRow> {
    let tables: Vec<&Table> = chosen.iter().map(|c| c.no_limits).collect::<Option<_>>()?;
    let sum = |f: fn(&Table) -> u64| tables.iter().map(|t| f(t)).sum::<u64>();
    let episodes = sum(|t| t.episodes);
    let steps = sum(|t| t.counts.saturated_steps);
    // Per-step means of each evaluation, recombined over all saturated steps.
    let per_step = |f: fn(&Table) -> f64| {
        let total: f64 = tables
            .iter()
            .map(|t| f(t) * t.counts.saturated_steps as f64)
            .sum();
        total / steps.max(1) as f64
    };
    let with_limits: u64 = chosen.iter().map(|c| c.table.counts.collision).sum();
    let with_episodes: u64 = chosen.iter().map(|c| c.table.episodes).sum();
    Some(NoLimitsRow {
        selection: sel,
        seeds: chosen.iter().map(|c| c.seed).collect(),
        collisions: Pooled::of(sum(|t| t.counts.collision), episodes),
        would_saturate: Pooled::of(sum(|t| t.counts.saturated), episodes),
        collisions_with_limits: Pooled::of(with_limits, with_episodes),
        accel_demand_mps2: per_step(|t| t.saturated_accel_demand_mps2),
        accel_limited_mps2: per_step(|t| t.saturated_accel_limited_mps2),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_uses_student_t() {
        let e = Estimate::of(&[1.0, 3.0]);
        // mean 2, s = √2, t(0.975, 1) = 12.706205 → half-width 12.706205.
        let [lo, hi] = e.ci95.unwrap();
        assert!((e.mean - 2.0).abs() < 1e-12 && (hi - 2.0 - 12.706205).abs() < 1e-5);
        assert!((lo - (2.0 - 12.706205)).abs() < 1e-5);
        assert!(Estimate::of(&[5.0]).ci95.is_none());
    }
}
