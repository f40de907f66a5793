//! Training curves across seeds (the paper's Fig. 4 for a study,
//! docs/MODEL.md §9): for each approach the mean over training seeds of the
//! smoothed episodic reward, with a band from the lowest to the highest seed
//! at every logged step, and optionally a second, dashed mean (the near-miss
//! term of the reward, shown apart from the rest).

use super::curve::{read_training_column, smooth, COLORS};
use super::plots::{render, DrawResult};
use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// One approach's seeds, summarised at every step they all logged.
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub label: String,
    /// (env_step, mean, lowest, highest) over the seeds.
    pub rows: Vec<(f64, f64, f64, f64)>,
}

impl Band {
    /// The band of `column` over the training CSVs `paths` (smoothed each,
    /// then summarised at the steps every file has, in step order).
    pub fn read(label: &str, paths: &[PathBuf], column: &str) -> Result<Self> {
        let curves = paths
            .iter()
            .map(|p| read_training_column(p, column, label).map(|c| smooth(&c.points)))
            .collect::<Result<Vec<_>>>()?;
        let first = curves.first().map_or(&[][..], |c| &c[..]);
        let rows = first
            .iter()
            .filter_map(|&(step, _)| {
                let ys: Vec<f64> = curves
                    .iter()
                    .filter_map(|c| c.iter().find(|p| p.0 == step).map(|p| p.1))
                    .collect();
                (ys.len() == curves.len()).then(|| {
                    let mean = ys.iter().sum::<f64>() / ys.len() as f64;
                    let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    (step, mean, lo, hi)
                })
            })
            .collect();
        Ok(Self {
            label: label.to_string(),
            rows,
        })
    }
}

/// The figure: `bands` as mean lines with shaded ranges, `dashed` as mean
/// lines only (same colour order).
pub fn band_figure(bands: &[Band], dashed: &[Band], title: &str, path: &Path) -> Result<()> {
    if bands.iter().all(|b| b.rows.is_empty()) {
        return Err(Error::Input(format!(
            "{}: the training logs have no finished episode to plot",
            path.display()
        )));
    }
    render(
        path,
        (1200, 800),
        &|root| draw(root, bands, dashed, title),
        &|root| draw(root, bands, dashed, title),
    )
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    bands: &[Band],
    dashed: &[Band],
    title: &str,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let all = bands.iter().chain(dashed).flat_map(|b| b.rows.iter());
    let (mut x_end, mut lo, mut hi) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, _, l, h) in all {
        (x_end, lo, hi) = (x_end.max(x), lo.min(l), hi.max(h));
    }
    let pad = 0.05 * (hi - lo).max(1e-6);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..x_end, (lo - pad)..(hi + pad))?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc("undiscounted episodic reward")
        .x_label_formatter(&|x| format!("{:.1}M", x / 1e6))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    for (k, b) in bands.iter().enumerate() {
        let col = COLORS[k % COLORS.len()];
        let mut outline: Vec<(f64, f64)> = b.rows.iter().map(|r| (r.0, r.3)).collect();
        outline.extend(b.rows.iter().rev().map(|r| (r.0, r.2)));
        chart.draw_series(std::iter::once(Polygon::new(
            outline,
            col.mix(0.18).filled(),
        )))?;
        chart
            .draw_series(LineSeries::new(
                b.rows.iter().map(|r| (r.0, r.1)),
                col.stroke_width(3),
            ))?
            .label(b.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(3)));
    }
    for (k, b) in dashed.iter().enumerate() {
        let col = COLORS[k % COLORS.len()];
        chart
            .draw_series(DashedLineSeries::new(
                b.rows.iter().map(|r| (r.0, r.1)),
                8,
                5,
                col.stroke_width(2),
            ))?
            .label(b.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(1)));
    }
    super::plots::draw_legend(&mut chart, 15, SeriesLabelPosition::LowerRight)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn band_is_mean_and_range_over_seeds_at_shared_steps() {
        let dir = std::env::temp_dir().join(format!("batchsim-bands-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, shift: f64, rows: usize| {
            let p = dir.join(name);
            let mut t = String::from("env_step,episodic_reward,near_miss_reward\n");
            for i in 0..rows {
                t += &format!("{},{},{}\n", 1000 * (i + 1), shift, -0.1);
            }
            std::fs::write(&p, t).unwrap();
            p
        };
        let paths = [write("a.csv", 1.0, 30), write("b.csv", 3.0, 20)];
        let b = Band::read("x", &paths, "episodic_reward").unwrap();
        assert_eq!(b.rows.len(), 20, "only the steps both logged");
        for r in &b.rows {
            assert!(
                (r.1 - 2.0).abs() < 1e-12 && r.2 == 1.0 && r.3 == 3.0,
                "{r:?}"
            );
        }
        let nm = Band::read("x", &paths, "near_miss_reward").unwrap();
        assert!(nm.rows.iter().all(|r| (r.1 + 0.1).abs() < 1e-12));
        let png = dir.join("f.png");
        band_figure(&[b], &[nm], "t", &png).unwrap();
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
