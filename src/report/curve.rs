//! The training curve of the paper's Fig. 4 (docs/MODEL.md §9): undiscounted
//! episodic reward against environment steps, read from a run folder's
//! `training.csv` (columns env_step, episodes, episodic_reward, critic_loss,
//! actor_loss, alpha, collision_rate, stop_rate, success_rate,
//! near_miss_reward, steps_per_s),
//! drawn raw (thin) and smoothed by a centred moving average over about 1/25
//! of the points (thick). A folder without its own `training.csv` is searched
//! for `*/training.csv` and `*/*/training.csv` (several seeds or approaches),
//! one curve each.

use super::plots::{render, y_range, DrawResult};
use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One training run's curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Label in the legend (the run folder relative to the searched root).
    pub label: String,
    /// (env_step, episodic_reward) rows with a finite reward.
    pub points: Vec<(f64, f64)>,
}

/// Read `env_step` and `episodic_reward` from a training CSV.
pub fn read_training_csv(path: &Path, label: &str) -> Result<Curve> {
    read_training_column(path, "episodic_reward", label)
}

/// Read `env_step` and the column `column` from a training CSV.
pub fn read_training_column(path: &Path, column: &str, label: &str) -> Result<Curve> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    // A last line without its newline is still being written (a run in
    // progress) or was cut off: it is left out, not read as a number cut short.
    let complete = match text.rfind('\n') {
        Some(end) => &text[..=end],
        None => &text,
    };
    let mut lines = complete.lines();
    let header: Vec<&str> = lines
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::trim)
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| Error::Parse {
                origin: path.display().to_string(),
                message: format!("no `{name}` column (header: {})", header.join(",")),
            })
    };
    let (ks, kr) = (col("env_step")?, col(column)?);
    let mut points = Vec::new();
    for (i, line) in lines.enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        if f.len() != header.len() {
            return Err(Error::Parse {
                origin: format!("{}:{}", path.display(), i + 2),
                message: format!(
                    "{} fields, the header has {}: {line}",
                    f.len(),
                    header.len()
                ),
            });
        }
        let num = |k: usize| f.get(k).and_then(|s| s.parse::<f64>().ok());
        let step = num(ks).ok_or_else(|| Error::Parse {
            origin: format!("{}:{}", path.display(), i + 2),
            message: format!("env_step is not a number: {line}"),
        })?;
        // Rows logged before the first finished episode have no reward.
        if let Some(r) = num(kr).filter(|r| r.is_finite()) {
            points.push((step, r));
        }
    }
    Ok(Curve {
        label: label.to_string(),
        points,
    })
}

/// The training CSVs of a run folder: its own, else those one or two levels down.
pub fn find_training_csvs(run: &Path) -> Result<Vec<(String, PathBuf)>> {
    let own = run.join("training.csv");
    if own.is_file() {
        let label = run
            .file_name()
            .map_or("run".into(), |n| n.to_string_lossy().to_string());
        return Ok(vec![(label, own)]);
    }
    let mut found = Vec::new();
    let mut dirs = vec![(String::new(), run.to_path_buf(), 0)];
    while let Some((prefix, dir, depth)) = dirs.pop() {
        let rd = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        for entry in rd.flatten() {
            let p = entry.path();
            if !p.is_dir() {
                continue;
            }
            let name = entry.file_name().to_string_lossy().to_string();
            let label = if prefix.is_empty() {
                name
            } else {
                format!("{prefix}/{name}")
            };
            if p.join("training.csv").is_file() {
                found.push((label, p.join("training.csv")));
            } else if depth == 0 {
                dirs.push((label, p, 1));
            }
        }
    }
    found.sort();
    if found.is_empty() {
        return Err(Error::Input(format!(
            "{}: no training.csv in it or in its sub-folders",
            run.display()
        )));
    }
    Ok(found)
}

/// Centred moving average with a window of about 1/25 of the points (odd, ≥ 1).
pub fn smooth(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let n = points.len();
    let half = (n / 50).max(if n >= 10 { 2 } else { 0 });
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for p in points {
        prefix.push(prefix.last().copied().unwrap_or(0.0) + p.1);
    }
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half + 1).min(n));
            (points[i].0, (prefix[b] - prefix[a]) / (b - a) as f64)
        })
        .collect()
}

pub(crate) const COLORS: [RGBColor; 8] = [
    RGBColor(20, 80, 200),
    RGBColor(210, 30, 30),
    RGBColor(30, 150, 60),
    RGBColor(140, 60, 170),
    RGBColor(230, 120, 0),
    RGBColor(0, 150, 160),
    RGBColor(120, 90, 40),
    RGBColor(90, 90, 90),
];

fn draw_curves<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    curves: &[Curve],
    title: &str,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let x_end = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let smoothed: Vec<Vec<(f64, f64)>> = curves.iter().map(|c| smooth(&c.points)).collect();
    let all = curves
        .iter()
        .map(|c| super::plots::Line::new("", c.points.clone(), BLACK, 1));
    let y = y_range(all.collect::<Vec<_>>().iter());
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..x_end, y)?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc("undiscounted episodic reward")
        .x_label_formatter(&|x| {
            if x_end >= 1e5 {
                format!("{:.1}M", x / 1e6)
            } else {
                format!("{x:.0}")
            }
        })
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (k, (c, s)) in curves.iter().zip(&smoothed).enumerate() {
        let col = COLORS[k % COLORS.len()];
        chart.draw_series(LineSeries::new(
            c.points.iter().copied(),
            col.mix(0.25).stroke_width(1),
        ))?;
        chart
            .draw_series(LineSeries::new(s.iter().copied(), col.stroke_width(3)))?
            .label(format!("{} (smoothed)", c.label))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3)));
    }
    super::plots::draw_legend(&mut chart, 15, SeriesLabelPosition::LowerRight)
}

/// Draw `curves` into `path` (PNG, or SVG for `.svg`).
pub fn training_figure(curves: &[Curve], title: &str, path: &Path) -> Result<()> {
    if curves.iter().all(|c| c.points.is_empty()) {
        return Err(Error::Input(format!(
            "{}: the training logs have no finished episode to plot",
            path.display()
        )));
    }
    render(
        path,
        (1200, 800),
        &|root| draw_curves(root, curves, title),
        &|root| draw_curves(root, curves, title),
    )
}

/// Read every training CSV of `run` and draw them into `out`; returns the CSVs used.
pub fn plot_run(run: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let found = find_training_csvs(run)?;
    let curves = found
        .iter()
        .map(|(label, p)| read_training_csv(p, label))
        .collect::<Result<Vec<_>>>()?;
    let title = format!("Training: episodic reward ({})", run.display());
    training_figure(&curves, &title, out)?;
    Ok(found.into_iter().map(|(_, p)| p).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_last_line_is_left_out_and_a_short_row_refused() {
        let dir = std::env::temp_dir().join(format!("batchsim-curve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("training.csv");
        let head = "env_step,episodes,episodic_reward\n";
        std::fs::write(&p, format!("{head}1000,0,\n2000,3,0.25\n3000,5,0.4")).unwrap();
        let c = read_training_csv(&p, "r").unwrap();
        assert_eq!(c.points, vec![(2000.0, 0.25)]);
        std::fs::write(&p, format!("{head}2000,3,0.25\n3000,0.4\n")).unwrap();
        let m = read_training_csv(&p, "r").unwrap_err().to_string();
        assert!(
            m.contains(":3") && m.contains("2 fields") && m.contains("3000,0.4"),
            "{m}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn smoothing_keeps_length_and_flattens_noise() {
        let pts: Vec<(f64, f64)> = (0..200)
            .map(|i| (i as f64, if i % 2 == 0 { 1.0 } else { -1.0 }))
            .collect();
        let s = smooth(&pts);
        assert_eq!(s.len(), pts.len());
        assert!(s[100].1.abs() < 0.25, "{}", s[100].1);
        assert_eq!(s[7].0, 7.0);
    }
}
