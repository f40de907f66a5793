//! Aggregating a sweep's finished runs: per approach (and per swept value),
//! the mean and 95 % interval across seeds of every Table II metric
//! (docs/MODEL.md §8, from each run's `eval.json`) and of training wall time
//! (`train.json`'s `wall_s`), plus the runs that are missing or failed.
//!
//! Interval: mean ± t₀.₉₇₅,ₙ₋₁ · s / √n with s the sample standard deviation
//! (n − 1 in the denominator); Student's t for n < 30, the normal 1.96 from
//! n = 30 on; no interval for n = 1.

use super::{ERROR_FILE, MARKER, RUNS_FILE};
use crate::error::{Error, Result};
use serde::Deserialize;
use serde_json::{json, Value};
use std::path::Path;

/// Table II keys of `eval.json`, in the paper's order.
pub const TABLE2: [&str; 11] = [
    "episodes",
    "saturation_rate",
    "collision_rate",
    "stop_rate",
    "success_rate",
    "cost_fuel_usd",
    "cost_electricity_usd",
    "cost_combined_usd",
    "avg_jerk",
    "merge_behind_rate",
    "merge_ahead_p1_rate",
];
/// The report's name for training wall time [s].
pub const WALL: &str = "train_wall_s";

/// Two-sided 95 % quantiles t₀.₉₇₅,df of Student's t for df = 1..=29.
const T975: [f64; 29] = [
    12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157,
    2.228139, 2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905, 2.109816, 2.100922,
    2.093024, 2.085963, 2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831,
    2.048407, 2.045230,
];

/// The 95 % two-sided critical value for `n` samples (t for n < 30, else 1.96).
pub fn critical_95(n: usize) -> f64 {
    match n {
        0 | 1 => f64::NAN,
        2..=29 => T975[n - 2],
        _ => 1.959964,
    }
}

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

fn read_json(path: &Path) -> Result<Value> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::Parse {
        origin: path.display().to_string(),
        message: e.to_string(),
    })
}

/// The planned runs recorded by `sweep --out` in `dir/runs.json`, if any.
pub fn planned_from_dir(dir: &Path) -> Result<Option<Vec<Planned>>> {
    let path = dir.join(RUNS_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    serde_json::from_value(read_json(&path)?)
        .map(Some)
        .map_err(|e| Error::Parse {
            origin: path.display().to_string(),
            message: e.to_string(),
        })
}

/// Aggregate the run folders of `dir`; `planned` (plan order) finds missing runs
/// and orders the rows.
pub fn collect(dir: &Path, planned: Option<&[Planned]>) -> Result<Report> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !n.starts_with('.'))
        .collect();
    names.sort();
    let mut report = Report::default();
    // (approach, axes) → (seeds, metric → values), in first-seen order.
    type Acc = (
        String,
        Vec<(String, String)>,
        Vec<u64>,
        Vec<(String, Vec<f64>)>,
    );
    let mut acc: Vec<Acc> = Vec::new();
    let mut order: Vec<String> = match planned {
        Some(p) => p.iter().map(|r| r.id.clone()).collect(),
        None => Vec::new(),
    };
    for n in &names {
        if !order.contains(n) {
            order.push(n.clone());
        }
    }
    for id in order {
        let run_dir = dir.join(&id);
        if !run_dir.is_dir() {
            report.missing.push(id);
            continue;
        }
        if !run_dir.join(MARKER).is_file() {
            if run_dir.join("config.toml").is_file() || run_dir.join(ERROR_FILE).is_file() {
                let msg = std::fs::read_to_string(run_dir.join(ERROR_FILE))
                    .map(|t| format!("failed: {}", t.lines().next().unwrap_or("").trim()))
                    .unwrap_or_else(|_| "incomplete (still running, or interrupted)".into());
                report.failed.push((id, msg));
            }
            continue;
        }
        let marker = read_json(&run_dir.join(MARKER))?;
        let approach = marker["approach"].as_str().unwrap_or("?").to_string();
        let seed = marker["seed"].as_u64().unwrap_or(0);
        let axes: Vec<(String, String)> =
            serde_json::from_value(marker["axes"].clone()).unwrap_or_default();
        let eval = read_json(&run_dir.join("eval.json"))?;
        let mut values: Vec<(String, f64)> = Vec::new();
        if let Some(obj) = eval.as_object() {
            for k in TABLE2 {
                if let Some(x) = obj.get(k).and_then(Value::as_f64) {
                    values.push((k.to_string(), x));
                }
            }
            let mut extra: Vec<(String, f64)> = obj
                .iter()
                .filter(|(k, _)| !TABLE2.contains(&k.as_str()))
                .filter_map(|(k, v)| v.as_f64().map(|x| (k.clone(), x)))
                .collect();
            extra.sort_by(|a, b| a.0.cmp(&b.0));
            values.extend(extra);
        }
        if let Ok(train) = read_json(&run_dir.join("train.json")) {
            if let Some(w) = train["wall_s"].as_f64() {
                values.push((WALL.to_string(), w));
            }
        }
        for (k, _) in &axes {
            if !report.axis_keys.contains(k) {
                report.axis_keys.push(k.clone());
            }
        }
        for (k, _) in &values {
            if !report.metrics.contains(k) {
                report.metrics.push(k.clone());
            }
        }
        let slot = match acc.iter().position(|g| g.0 == approach && g.1 == axes) {
            Some(i) => i,
            None => {
                acc.push((approach, axes, Vec::new(), Vec::new()));
                acc.len() - 1
            }
        };
        let g = &mut acc[slot];
        g.2.push(seed);
        for (k, x) in values.into_iter().filter(|(_, x)| x.is_finite()) {
            match g.3.iter_mut().find(|(m, _)| *m == k) {
                Some((_, v)) => v.push(x),
                None => g.3.push((k, vec![x])),
            }
        }
    }
    // Keep TABLE2 first, then extra eval keys, then wall time last.
    report.metrics.sort_by_key(|m| {
        (
            m == WALL,
            TABLE2.iter().position(|t| t == m).unwrap_or(TABLE2.len()),
        )
    });
    report.groups = acc
        .into_iter()
        .map(|(approach, axes, seeds, vals)| Group {
            approach,
            axes,
            seeds,
            stats: vals.into_iter().map(|(k, v)| (k, Stat::of(&v))).collect(),
        })
        .collect();
    Ok(report)
}

/// A number with about four significant digits.
fn num(x: f64) -> String {
    if !x.is_finite() {
        return String::new();
    }
    if x == 0.0 {
        return "0".into();
    }
    let decimals = (3 - x.abs().log10().floor() as i32).clamp(0, 8) as usize;
    format!("{x:.decimals$}")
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
                        let mut c = num(st.mean);
                        if st.n > 1 {
                            c += &format!(" ± {}", num(st.half_width));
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

    /// JSON: groups with per-metric `{n, mean, sd, ci95: [low, high]}`, missing, failed.
    pub fn to_json(&self) -> Value {
        let opt = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
        let groups: Vec<Value> = self
            .groups
            .iter()
            .map(|g| {
                let metrics: serde_json::Map<String, Value> = g
                    .stats
                    .iter()
                    .map(|(m, st)| {
                        let ci = if st.n > 1 { json!([st.mean - st.half_width, st.mean + st.half_width]) } else { Value::Null };
                        (m.clone(), json!({"n": st.n, "mean": st.mean, "sd": opt(st.sd), "ci95": ci}))
                    })
                    .collect();
                json!({"approach": g.approach, "axes": g.axes, "seeds": g.seeds, "metrics": metrics})
            })
            .collect();
        let failed: Vec<Value> = self
            .failed
            .iter()
            .map(|(id, m)| json!({"id": id, "message": m}))
            .collect();
        json!({"groups": groups, "missing": self.missing, "failed": failed})
    }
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
        assert_eq!(critical_95(30), 1.959964);
        assert_eq!(critical_95(29), 2.048407);
    }

    #[test]
    fn numbers_keep_four_significant_digits() {
        assert_eq!(num(0.011234), "0.01123");
        assert_eq!(num(123.456), "123.5");
        assert_eq!(num(-0.5), "-0.5000");
        assert_eq!(num(f64::NAN), "");
    }
}
