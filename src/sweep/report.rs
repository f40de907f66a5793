//! Aggregating a sweep's finished runs: per approach (and per swept value),
//! the mean and 95 % interval across seeds of every Table II metric
//! (docs/MODEL.md §8, from each run's `eval.json`) and of training wall time
//! (`train.json`'s `wall_s`), plus the runs that are missing or failed.
//!
//! Interval: mean ± t₀.₉₇₅,ₙ₋₁ · s / √n with s the sample standard deviation
//! (n − 1 in the denominator); Student's t for n < 30, the normal 1.96 from
//! n = 30 on; no interval for n = 1.

use super::{Marker, ERROR_FILE, MARKER, RUNS_FILE};
use crate::error::{Error, Result};
use crate::eval::intervals::critical_95;
use crate::eval::metrics::METRICS;
use crate::fsio::read_json;
use crate::pipeline::evaluate::read_eval;
use crate::pipeline::TrainRecord;
use crate::report::format::sig4;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The report's name for training wall time \[s].
pub const WALL: &str = "train_wall_s";

/// Mean and 95 % interval of one metric over seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stat {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (NaN for n < 2).
    pub sd: f64,
    /// Half-width of the 95 % interval (NaN for n < 2).
    pub half_width: f64,
}

impl Stat {
    /// Statistics of `values` (at least one).
    pub fn of(values: &[f64]) -> Stat {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            f64::NAN
        };
        Stat {
            n,
            mean,
            sd,
            half_width: critical_95(n) * sd / (n as f64).sqrt(),
        }
    }
}

/// One planned run as listed in `runs.json`.
#[derive(Debug, Clone, Deserialize)]
pub struct Planned {
    pub id: String,
    pub approach: String,
    pub seed: u64,
    #[serde(default)]
    pub axes: Vec<(String, String)>,
}

/// Runs sharing approach and axis values: one row of the report.
#[derive(Debug, Clone)]
pub struct Group {
    pub approach: String,
    pub axes: Vec<(String, String)>,
    pub seeds: Vec<u64>,
    /// `(metric, stat)` for every metric with at least one value.
    pub stats: Vec<(String, Stat)>,
}

/// The aggregate of an output folder.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub axis_keys: Vec<String>,
    pub metrics: Vec<String>,
    pub groups: Vec<Group>,
    /// Planned runs with no folder.
    pub missing: Vec<String>,
    /// `(id, message)` for folders without a completion marker.
    pub failed: Vec<(String, String)>,
}

/// The planned runs recorded by `sweep --out` in `dir/runs.json`, if any.
pub fn planned_from_dir(dir: &Path) -> Result<Option<Vec<Planned>>> {
    let path = dir.join(RUNS_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    read_json(&path).map(Some)
}

/// The values of one finished run: every metric of `eval.json`, then the
/// training wall time from `train.json` (if readable).
fn run_values(run_dir: &Path) -> Result<Vec<(&'static str, f64)>> {
    let eval = read_eval(run_dir)?;
    let mut values: Vec<(&'static str, f64)> = METRICS
        .iter()
        .map(|m| (m.key, (m.value)(&eval.table)))
        .collect();
    if let Ok(train) = read_json::<TrainRecord>(&run_dir.join("train.json")) {
        values.push((WALL, train.wall_s));
    }
    Ok(values)
}

/// Runs of one approach and axis values, gathered before their statistics.
struct GroupAcc {
    approach: String,
    axes: Vec<(String, String)>,
    seeds: Vec<u64>,
    /// `(metric, values)`, metrics in first-seen order.
    values: Vec<(String, Vec<f64>)>,
}

impl GroupAcc {
    fn add(&mut self, seed: u64, values: Vec<(&'static str, f64)>) {
        self.seeds.push(seed);
        for (k, x) in values.into_iter().filter(|(_, x)| x.is_finite()) {
            match self.values.iter_mut().find(|(m, _)| m == k) {
                Some((_, v)) => v.push(x),
                None => self.values.push((k.to_string(), vec![x])),
            }
        }
    }
}

/// Why a planned run's folder holds no result, if it is failed or
/// incomplete (`None` for a folder that was never started).
fn failure_of(run_dir: &Path) -> Option<String> {
    if !(run_dir.join("config.toml").is_file() || run_dir.join(ERROR_FILE).is_file()) {
        return None;
    }
    Some(
        std::fs::read_to_string(run_dir.join(ERROR_FILE))
            .map(|t| format!("failed: {}", t.lines().next().unwrap_or("").trim()))
            .unwrap_or_else(|_| "incomplete (still running, or interrupted)".into()),
    )
}

/// The run ids to report: the plan's in plan order, then other folders of
/// `dir` in name order.
fn run_order(dir: &Path, planned: Option<&[Planned]>) -> Result<Vec<String>> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    names.sort();
    let mut order: Vec<String> = planned
        .map(|p| p.iter().map(|r| r.id.clone()).collect())
        .unwrap_or_default();
    for n in names {
        if !order.contains(&n) {
            order.push(n);
        }
    }
    Ok(order)
}

/// Aggregate the run folders of `dir`; `planned` (plan order) finds missing runs
/// and orders the rows.
pub fn collect(dir: &Path, planned: Option<&[Planned]>) -> Result<Report> {
    let mut report = Report::default();
    let mut acc: Vec<GroupAcc> = Vec::new();
    for id in run_order(dir, planned)? {
        let run_dir = dir.join(&id);
        if !run_dir.is_dir() {
            report.missing.push(id);
            continue;
        }
        if !run_dir.join(MARKER).is_file() {
            if let Some(msg) = failure_of(&run_dir) {
                report.failed.push((id, msg));
            }
            continue;
        }
        let marker: Marker = read_json(&run_dir.join(MARKER))?;
        let values = run_values(&run_dir)?;
        for (k, _) in &marker.axes {
            if !report.axis_keys.contains(k) {
                report.axis_keys.push(k.clone());
            }
        }
        for (k, _) in &values {
            if !report.metrics.iter().any(|m| m == k) {
                report.metrics.push(k.to_string());
            }
        }
        let slot = acc
            .iter()
            .position(|g| g.approach == marker.approach && g.axes == marker.axes);
        let g = match slot {
            Some(i) => &mut acc[i],
            None => {
                acc.push(GroupAcc {
                    approach: marker.approach,
                    axes: marker.axes,
                    seeds: Vec::new(),
                    values: Vec::new(),
                });
                acc.last_mut().expect("just pushed")
            }
        };
        g.add(marker.seed, values);
    }
    report.groups = acc
        .into_iter()
        .map(|g| Group {
            approach: g.approach,
            axes: g.axes,
            seeds: g.seeds,
            stats: g
                .values
                .into_iter()
                .map(|(k, v)| (k, Stat::of(&v)))
                .collect(),
        })
        .collect();
    Ok(report)
}

impl Group {
    fn stat(&self, metric: &str) -> Option<&Stat> {
        self.stats.iter().find(|(m, _)| m == metric).map(|(_, s)| s)
    }
    fn axis(&self, key: &str) -> &str {
        self.axes
            .iter()
            .find(|(k, _)| k == key)
            .map_or("", |(_, v)| v.as_str())
    }
}

impl Report {
    /// Markdown: one row per group, `mean ± half-width` cells, then missing and failed runs.
    pub fn to_markdown(&self) -> String {
        let mut s = String::from("# Sweep report\n\nMean ± 95 % interval across seeds (Student's t for n < 30); n = finished runs.\n\n");
        let mut head = vec!["approach".to_string()];
        head.extend(self.axis_keys.iter().cloned());
        head.push("n".into());
        head.extend(self.metrics.iter().cloned());
        s += &format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(head.len()));
        for g in &self.groups {
            let mut row = vec![g.approach.clone()];
            row.extend(self.axis_keys.iter().map(|k| g.axis(k).to_string()));
            row.push(g.seeds.len().to_string());
            for m in &self.metrics {
                row.push(match g.stat(m) {
                    None => "—".into(),
                    Some(st) => {
                        let mut c = sig4(st.mean);
                        if st.n > 1 {
                            c += &format!(" ± {}", sig4(st.half_width));
                        }
                        if st.n != g.seeds.len() {
                            c += &format!(" (n={})", st.n);
                        }
                        c
                    }
                });
            }
            s += &format!("| {} |\n", row.join(" | "));
        }
        if !self.missing.is_empty() {
            s += &format!(
                "\n## Missing runs ({}: planned, no folder)\n\n",
                self.missing.len()
            );
            s += &self
                .missing
                .iter()
                .map(|id| format!("- {id}\n"))
                .collect::<String>();
        }
        if !self.failed.is_empty() {
            s += &format!("\n## Failed or incomplete runs ({})\n\n", self.failed.len());
            s += &self
                .failed
                .iter()
                .map(|(id, m)| format!("- {id}: {m}\n"))
                .collect::<String>();
        }
        s
    }

    /// CSV, one line per group and metric:
    /// `approach,<axes…>,metric,n,mean,sd,ci95_low,ci95_high,ci95_half_width`.
    pub fn to_csv(&self) -> String {
        let mut head = vec!["approach".to_string()];
        head.extend(self.axis_keys.iter().cloned());
        head.extend(
            [
                "metric",
                "n",
                "mean",
                "sd",
                "ci95_low",
                "ci95_high",
                "ci95_half_width",
            ]
            .map(String::from),
        );
        let mut s = head
            .iter()
            .map(|h| csv_field(h))
            .collect::<Vec<_>>()
            .join(",")
            + "\n";
        let f = |x: f64| {
            if x.is_finite() {
                format!("{x}")
            } else {
                String::new()
            }
        };
        for g in &self.groups {
            for m in &self.metrics {
                let Some(st) = g.stat(m) else { continue };
                let mut row = vec![csv_field(&g.approach)];
                row.extend(self.axis_keys.iter().map(|k| csv_field(g.axis(k))));
                row.push(csv_field(m));
                row.push(st.n.to_string());
                row.extend(
                    [
                        st.mean,
                        st.sd,
                        st.mean - st.half_width,
                        st.mean + st.half_width,
                        st.half_width,
                    ]
                    .map(f),
                );
                s += &(row.join(",") + "\n");
            }
        }
        s
    }

    /// The JSON form: groups with per-metric `{n, mean, sd, ci95: [low, high]}`, missing, failed.
    pub fn to_json(&self) -> ReportJson {
        let finite = |x: f64| x.is_finite().then_some(x);
        let groups = self
            .groups
            .iter()
            .map(|g| GroupJson {
                approach: g.approach.clone(),
                axes: g.axes.clone(),
                seeds: g.seeds.clone(),
                metrics: g
                    .stats
                    .iter()
                    .map(|(m, st)| {
                        let ci95 = (st.n > 1)
                            .then_some([st.mean - st.half_width, st.mean + st.half_width]);
                        let stat = StatJson {
                            n: st.n,
                            mean: st.mean,
                            sd: finite(st.sd),
                            ci95,
                        };
                        (m.clone(), stat)
                    })
                    .collect(),
            })
            .collect();
        let failed = self
            .failed
            .iter()
            .map(|(id, message)| FailedJson {
                id: id.clone(),
                message: message.clone(),
            })
            .collect();
        ReportJson {
            groups,
            missing: self.missing.clone(),
            failed,
        }
    }
}

/// `batchsim report --json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportJson {
    pub groups: Vec<GroupJson>,
    /// Planned runs with no folder.
    pub missing: Vec<String>,
    pub failed: Vec<FailedJson>,
}

/// One group of [`ReportJson`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GroupJson {
    pub approach: String,
    pub axes: Vec<(String, String)>,
    pub seeds: Vec<u64>,
    pub metrics: BTreeMap<String, StatJson>,
}

/// One metric's statistics across seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatJson {
    pub n: usize,
    pub mean: f64,
    /// Sample standard deviation (none for one seed).
    pub sd: Option<f64>,
    /// Student-t 95 % interval of the mean (none for one seed).
    pub ci95: Option<[f64; 2]>,
}

/// A failed or incomplete run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedJson {
    pub id: String,
    pub message: String,
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_uses_sample_sd_and_student_t() {
        let s = Stat::of(&[2.0, 4.0, 6.0, 8.0]);
        // mean 5, s² = 20/3, t(0.975, 3) = 3.182446.
        assert_eq!((s.n, s.mean), (4, 5.0));
        assert!((s.sd - (20.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert!((s.half_width - 3.182446 * s.sd / 2.0).abs() < 1e-12);
        let one = Stat::of(&[3.0]);
        assert!(one.mean == 3.0 && one.sd.is_nan() && one.half_width.is_nan());
        assert_eq!(critical_95(30), crate::eval::intervals::Z95);
        assert_eq!(critical_95(29), 2.048407);
    }
}
