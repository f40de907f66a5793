//! The episode figure in the style of the paper's Figs. 5–6 (docs/MODEL.md §9):
//! eight panels against time — distances to the merge point of the merging
//! vehicle and its four observed neighbours; their speeds; the merging
//! vehicle's acceleration; its jerk; the powertrain powers P_d, P_eng, P_mg,
//! P_fbk, P_b; the battery SOC; the energy cost per step; its running sum.
//! (Acceleration and jerk share a panel in the paper; apart, both axes stay
//! readable.) Power-limit saturated steps are shaded in every panel.
//!
//! Drawn with `plotters` (PNG through its bitmap backend, SVG when the file
//! name ends in `.svg`); text uses DejaVu Sans, compiled into the binary
//! (`assets/fonts/`, Bitstream Vera licence), so no system font is needed.

use crate::eval::trace::Trace;
use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

/// DejaVu Sans, registered as plotters' "sans-serif" family.
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Register the built-in font once (plotters' ab_glyph backend has no system fonts).
pub fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            plotters::style::register_font("sans-serif", style, FONT)
                .unwrap_or_else(|_| panic!("the built-in DejaVu Sans parses"));
        }
    });
}

/// Errors of a drawing backend, with the file they concern.
pub(crate) type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

pub(crate) fn draw_error(path: &Path, e: Box<dyn std::error::Error>) -> Error {
    Error::Input(format!("{}: drawing failed: {e}", path.display()))
}

/// A figure's file must end in `.png` or `.svg` (the two formats drawn);
/// checked before anything is computed or written.
pub fn check_figure_path(path: &Path) -> Result<()> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    if ["png", "svg"].iter().any(|k| ext.eq_ignore_ascii_case(k)) {
        Ok(())
    } else {
        Err(Error::invalid(
            "figure file",
            path.display(),
            "a name ending in .png or .svg".into(),
        ))
    }
}

/// Draw with `f` into a PNG or (for `.svg`) an SVG file of `size` pixels.
pub(crate) fn render(
    path: &Path,
    size: (u32, u32),
    f: &dyn Fn(&DrawingArea<BitMapBackend<'_>, Shift>) -> DrawResult,
    g: &dyn Fn(&DrawingArea<SVGBackend<'_>, Shift>) -> DrawResult,
) -> Result<()> {
    check_figure_path(path)?;
    ensure_font();
    crate::fsio::create_parent(path)?;
    let svg = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("svg"));
    let r = if svg {
        let root = SVGBackend::new(path, size).into_drawing_area();
        g(&root).and_then(|_| root.present().map_err(|e| e.into()))
    } else {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        f(&root).and_then(|_| root.present().map_err(|e| e.into()))
    };
    r.map_err(|e| draw_error(path, e))
}

/// One line of a panel.
pub(crate) struct Line {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub width: u32,
}

impl Line {
    pub fn new(label: &str, points: Vec<(f64, f64)>, color: RGBColor, width: u32) -> Self {
        Self {
            label: label.to_string(),
            points,
            color,
            width,
        }
    }
}

/// The acceleration panel's lines: the achieved acceleration, and under
/// seq-accel the demanded one (the two differ in power-limit saturated
/// steps, as in the paper's Fig. 6).
fn accel_lines(tr: &Trace, a: Vec<(f64, f64)>, a_demand: Vec<(f64, f64)>) -> Vec<Line> {
    let mut lines = vec![Line::new("a", a, RGBColor(20, 80, 200), 3)];
    if tr.rows.iter().any(|r| r.a_demand.is_finite()) {
        lines.push(Line::new(
            "a_d (demand)",
            a_demand,
            RGBColor(210, 30, 30),
            2,
        ));
    }
    lines
}

/// Padded y range of some lines.
pub(crate) fn y_range<'a>(lines: impl Iterator<Item = &'a Line>) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in lines.flat_map(|l| l.points.iter()) {
        if p.1.is_finite() {
            lo = lo.min(p.1);
            hi = hi.max(p.1);
        }
    }
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    let pad = if hi > lo {
        0.06 * (hi - lo)
    } else {
        lo.abs().max(1.0) * 0.1
    };
    lo - pad..hi + pad
}

/// One panel: a title, a y-axis label with unit, and its lines.
pub(crate) struct Panel<'a> {
    pub title: &'a str,
    pub y_label: &'a str,
    pub lines: Vec<Line>,
}

const LEGEND_BG: RGBAColor = RGBAColor(255, 255, 255, 0.85);
const SHADE: RGBAColor = RGBAColor(255, 170, 60, 0.3);

pub(crate) fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    x: Range<f64>,
    x_label: &str,
    p: &Panel<'_>,
    shaded: &[(f64, f64)],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let y = y_range(p.lines.iter());
    let mut b = ChartBuilder::on(area);
    b.caption(p.title, ("sans-serif", 20))
        .margin(8)
        .x_label_area_size(40)
        .y_label_area_size(70);
    let mut chart = b.build_cartesian_2d(x.clone(), y.clone())?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(p.y_label)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    chart.draw_series(
        shaded
            .iter()
            .map(|&(a, b)| Rectangle::new([(a, y.start), (b, y.end)], SHADE.filled())),
    )?;
    for l in &p.lines {
        let c = l.color;
        chart
            .draw_series(LineSeries::new(
                l.points.iter().copied(),
                c.stroke_width(l.width),
            ))?
            .label(l.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3)));
    }
    draw_legend(&mut chart, 13, SeriesLabelPosition::UpperLeft)
}

/// The legend of every figure: framed, on a translucent white ground.
pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    font_px: u32,
    at: SeriesLabelPosition,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .background_style(LEGEND_BG)
        .border_style(BLACK)
        .label_font(("sans-serif", font_px))
        .position(at)
        .draw()?;
    Ok(())
}

/// Time spans [t_start, t_end] of consecutive saturated steps (a step's
/// span is (t − Δt, t]).
pub fn saturated_spans(trace: &Trace) -> Vec<(f64, f64)> {
    let mut spans: Vec<(f64, f64)> = Vec::new();
    for r in trace.rows.iter().filter(|r| r.saturated) {
        let t = r.step as f64 * trace.dt;
        match spans.last_mut() {
            Some(s) if (s.1 - (t - trace.dt)).abs() < 1e-9 => s.1 = t,
            _ => spans.push((t - trace.dt, t)),
        }
    }
    spans
}

const MERGING: RGBColor = RGBColor(0, 0, 0);
const NEIGHBOUR_COLORS: [RGBColor; 4] = [
    RGBColor(120, 170, 230), // p2
    RGBColor(20, 80, 200),   // p1
    RGBColor(210, 30, 30),   // f1
    RGBColor(240, 140, 120), // f2
];
const NEIGHBOUR_NAMES: [&str; 4] = ["p2", "p1", "f1", "f2"];

fn panels(tr: &Trace) -> Vec<Panel<'static>> {
    let t = |r: &crate::env::StepInfo| r.step as f64 * tr.dt;
    let col = |f: &dyn Fn(&crate::env::StepInfo) -> f64| -> Vec<(f64, f64)> {
        tr.rows.iter().map(|r| (t(r), f(r))).collect()
    };
    let with_neighbours = |own: &dyn Fn(&crate::env::StepInfo) -> f64, k: usize| {
        let mut lines = vec![Line::new("merging", col(own), MERGING, 3)];
        for (j, name) in NEIGHBOUR_NAMES.iter().enumerate() {
            let pts = col(&|r| {
                if k == 0 {
                    r.neighbours[j].0
                } else {
                    r.neighbours[j].1
                }
            });
            lines.push(Line::new(name, pts, NEIGHBOUR_COLORS[j], 2));
        }
        lines
    };
    let kw = |f: fn(&crate::env::StepInfo) -> f64| col(&|r| f(r) / 1000.0);
    let mut cum = 0.0;
    let cum_cost: Vec<(f64, f64)> = tr
        .rows
        .iter()
        .map(|r| {
            cum += r.cost_fuel + r.cost_elec;
            (t(r), cum)
        })
        .collect();
    vec![
        Panel {
            title: "Distance to the merge point",
            y_label: "d [m]",
            lines: with_neighbours(&|r| r.d, 0),
        },
        Panel {
            title: "Speed",
            y_label: "v [m/s]",
            lines: with_neighbours(&|r| r.v, 1),
        },
        Panel {
            title: "Acceleration",
            y_label: "a [m/s²]",
            lines: accel_lines(tr, col(&|r| r.a), col(&|r| r.a_demand)),
        },
        Panel {
            title: "Jerk",
            y_label: "j [m/s³]",
            lines: vec![Line::new("j", col(&|r| r.jerk), RGBColor(230, 120, 0), 3)],
        },
        Panel {
            title: "Powertrain powers",
            y_label: "power [kW]",
            lines: vec![
                Line::new("P_d", kw(|r| r.p_d), RGBColor(80, 80, 80), 7),
                Line::new("P_eng", kw(|r| r.p_eng), RGBColor(210, 30, 30), 2),
                Line::new("P_mg", kw(|r| r.p_mg), RGBColor(20, 80, 200), 2),
                Line::new("P_fbk", kw(|r| r.p_fbk), RGBColor(140, 80, 20), 2),
                Line::new("P_b", kw(|r| r.p_b), RGBColor(30, 150, 60), 2),
            ],
        },
        Panel {
            title: "Battery state of charge",
            y_label: "SOC [-]",
            lines: vec![Line::new("SOC", col(&|r| r.soc), RGBColor(30, 150, 60), 3)],
        },
        Panel {
            title: "Energy cost",
            y_label: "c [1e-4 USD/step]",
            lines: vec![Line::new(
                "c",
                col(&|r| (r.cost_fuel + r.cost_elec) * 1e4),
                RGBColor(120, 40, 160),
                3,
            )],
        },
        Panel {
            title: "Cumulative energy cost",
            y_label: "sum of c [USD]",
            lines: vec![Line::new("sum of c", cum_cost, RGBColor(100, 100, 100), 3)],
        },
    ]
}

fn draw_episode<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    tr: &Trace,
    title: &str,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 26))?;
    let t_end = tr
        .rows
        .last()
        .map_or(1.0, |r| r.step as f64 * tr.dt)
        .max(tr.dt);
    let shaded = saturated_spans(tr);
    let panels = panels(tr);
    for (area, p) in root.split_evenly((4, 2)).iter().zip(&panels) {
        draw_panel(area, 0.0..t_end, "t [s]", p, &shaded)?;
    }
    Ok(())
}

/// Draw the episode figure of `trace` into `path` (PNG, or SVG for `.svg`).
pub fn episode_figure(trace: &Trace, title: &str, path: &Path) -> Result<()> {
    if trace.rows.is_empty() {
        return Err(Error::Input("an empty trace has no figure".into()));
    }
    let title = if saturated_spans(trace).is_empty() {
        title.to_string()
    } else {
        format!("{title} — shaded: power-limit saturation")
    };
    render(
        path,
        (1600, 1700),
        &|root| draw_episode(root, trace, &title),
        &|root| draw_episode(root, trace, &title),
    )
}
