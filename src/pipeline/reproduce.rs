//! The whole study end to end (docs/MODEL.md §7–§9): for every approach and seed,
//! train into `DIR/<approach>/seed<k>/`, evaluate the checkpoint (Table II,
//! `eval.json`), record and draw a showcase episode (`trace.csv`,
//! `episode.png`: merge-ahead for co-opt and seq-power, a saturated one for
//! seq-accel, as in the paper's Figs. 5–6, else the first episode), draw the
//! training curves of all seeds (`DIR/<approach>/training.png`), and write
//! `DIR/REPORT.md` with Table II beside the paper's figures, the figures,
//! the effective configs and the measured wall time of every phase.
//!
//! Training and checkpoint loading are passed in, so the pipeline can be
//! tested with a stand-in trainer and a built-in policy.

use super::{evaluate_into, TrainSummary};
use crate::eval::metrics::{metric, Metric};
use crate::eval::trace::{outcome_name, record_episode, write_csv, Select, Trace};
use crate::eval::{EvalOptions, EvalReport};
use crate::policy::Policy;
use crate::report::format::with_interval;
use crate::sac::TrainOptions;
use crate::{Approach, Config};
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What to reproduce.
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub out: PathBuf,
    pub approaches: Vec<Approach>,
    /// Training seeds 0..seeds per approach.
    pub seeds: u64,
    /// Training budget per run [env steps].
    pub steps: u64,
    /// Test budget per run [env steps].
    pub eval_steps: u64,
    /// Test environments of seed k use seed `eval_seed + k`.
    pub eval_seed: u64,
    /// Worker threads of the trainer (0 = all cores).
    pub threads: usize,
    pub quiet: bool,
}

/// The trainer: [`super::train_run`] for real runs; threads, then options.
pub type TrainFn<'a> = &'a dyn Fn(&Config, usize, &TrainOptions) -> Result<TrainSummary>;
/// The checkpoint loader: `policy::from_checkpoint` for real runs.
pub type LoadFn<'a> = &'a dyn Fn(&Path, &Config) -> crate::Result<Box<dyn Policy>>;

/// One approach × seed.
#[derive(Debug, Clone)]
pub struct RunRecord {
    pub approach: Approach,
    pub seed: u64,
    pub dir: PathBuf,
    pub train: TrainSummary,
    pub eval: EvalReport,
    pub eval_s: f64,
    /// Showcase episode: which kind, episodes tried, outcome.
    pub showcase: (Select, u64, &'static str),
    pub trace_s: f64,
}

/// Everything `reproduce` did.
#[derive(Debug, Clone)]
pub struct ReproduceSummary {
    pub runs: Vec<RunRecord>,
    pub report: PathBuf,
    pub notes: Vec<String>,
    pub wall_s: f64,
}

/// The showcase episode kind of an approach (paper Figs. 5–6).
pub fn showcase(approach: Approach) -> Select {
    match approach {
        Approach::SeqAccel => Select::Saturated,
        _ => Select::MergeAhead,
    }
}

fn run_one(
    cfg: &Config,
    opts: &ReproduceOptions,
    seed: u64,
    train: TrainFn<'_>,
    load: LoadFn<'_>,
    notes: &mut Vec<String>,
) -> Result<RunRecord> {
    let approach = cfg.run.approach;
    let dir = opts.out.join(approach.name()).join(format!("seed{seed}"));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let run = TrainOptions {
        quiet: opts.quiet,
        keep_resume_state: false,
        ..TrainOptions::new(&dir)
    };
    let summary =
        train(cfg, opts.threads, &run).with_context(|| format!("training {}", dir.display()))?;
    let mut policy = load(&summary.checkpoint, cfg)
        .with_context(|| format!("loading {}", summary.checkpoint.display()))?;
    let t = Instant::now();
    let eval_opts = EvalOptions {
        episodes: None,
        steps: opts.eval_steps,
        seed: opts.eval_seed + seed,
        envs: 256,
        progress: !opts.quiet,
    };
    let eval = evaluate_into(
        &dir,
        cfg,
        policy.as_mut(),
        &summary.checkpoint,
        &eval_opts,
        opts.threads,
    )?;
    let eval_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let want = showcase(approach);
    let trace: Trace = match record_episode(cfg, policy.as_mut(), eval_opts.seed, want, 1000) {
        Ok(tr) => tr,
        Err(e) => {
            notes.push(format!(
                "{} seed {seed}: {e}; the figure shows the first episode instead",
                approach.name()
            ));
            record_episode(cfg, policy.as_mut(), eval_opts.seed, Select::Any, 1)?
        }
    };
    write_csv(&trace, &dir.join("trace.csv"))?;
    let title = format!(
        "{} seed {seed}: test episode {} ({}, {})",
        approach.name(),
        trace.episodes_tried,
        trace.select.name(),
        outcome_name(Some(trace.stats.outcome))
    );
    crate::report::plots::episode_figure(&trace, &title, &dir.join("episode.png"))?;
    Ok(RunRecord {
        approach,
        seed,
        dir,
        train: summary,
        eval,
        eval_s,
        showcase: (
            trace.select,
            trace.episodes_tried,
            outcome_name(Some(trace.stats.outcome)),
        ),
        trace_s: t.elapsed().as_secs_f64(),
    })
}

/// Train, evaluate and report every approach × seed of `opts` under `base`.
pub fn reproduce(
    base: &Config,
    opts: &ReproduceOptions,
    train: TrainFn<'_>,
    load: LoadFn<'_>,
) -> Result<ReproduceSummary> {
    anyhow::ensure!(opts.seeds >= 1, "--seeds must be at least 1");
    // The largest run, before the first one starts (runs go one at a time).
    let largest = opts
        .approaches
        .iter()
        .map(|&a| {
            let mut cfg = base.clone();
            cfg.run.approach = a;
            let train = super::memory::train(&cfg, 0);
            let eval = super::memory::eval(&cfg, 256, "256, fixed");
            match super::memory::total(&train) >= super::memory::total(&eval) {
                true => train,
                false => eval,
            }
        })
        .max_by_key(|items| super::memory::total(items))
        .unwrap_or_default();
    crate::mem::ensure_fits(&largest)?;
    let t0 = Instant::now();
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let mut runs = Vec::new();
    let mut notes = Vec::new();
    let mut configs = Vec::new();
    for &approach in &opts.approaches {
        let mut cfg = base.clone();
        cfg.run.approach = approach;
        cfg.run.steps = opts.steps;
        let adir = opts.out.join(approach.name());
        std::fs::create_dir_all(&adir)?;
        crate::fsio::write_atomic(&adir.join("config.toml"), cfg.to_toml().as_bytes())?;
        configs.push((approach, cfg.to_toml()));
        for seed in 0..opts.seeds {
            cfg.run.seed = seed;
            runs.push(run_one(&cfg, opts, seed, train, load, &mut notes)?);
        }
        if let Err(e) = crate::report::curve::plot_run(&adir, &adir.join("training.png")) {
            notes.push(format!("{}: no training curve: {e}", approach.name()));
        }
    }
    let report = opts.out.join("REPORT.md");
    let wall_s = t0.elapsed().as_secs_f64();
    crate::fsio::write_atomic(
        &report,
        report_md(opts, &runs, &configs, &notes, wall_s).as_bytes(),
    )?;
    Ok(ReproduceSummary {
        runs,
        report,
        notes,
        wall_s,
    })
}

/// Table II columns of the report, by metric key.
const COLUMNS: [&str; 9] = [
    "saturation_rate",
    "collision_rate",
    "stop_rate",
    "success_rate",
    "cost_combined_usd",
    "cost_fuel_usd",
    "cost_electricity_usd",
    "avg_jerk",
    "merge_behind_rate",
];

fn columns() -> impl Iterator<Item = &'static Metric> {
    COLUMNS
        .iter()
        .map(|k| metric(k).expect("a known metric key"))
}

fn report_md(
    opts: &ReproduceOptions,
    runs: &[RunRecord],
    configs: &[(Approach, String)],
    notes: &[String],
    wall_s: f64,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# batchsim reproduction\n");
    let _ = writeln!(
        s,
        "{} seed(s) per approach, {} training steps, {} test steps per run (test seed {} + k); \
         total wall time {:.1} s.\n",
        opts.seeds, opts.steps, opts.eval_steps, opts.eval_seed, wall_s
    );
    let _ = writeln!(s, "## Table II\n");
    let _ = writeln!(
        s,
        "Ours: value [95 % CI] (Wilson for rates, normal for means); paper: docs/MODEL.md §8.\n"
    );
    let mut head = String::from("| approach | run | episodes |");
    let mut rule = String::from("|---|---|---|");
    for m in columns() {
        let _ = write!(head, " {} |", m.heading);
        rule.push_str("---|");
    }
    let _ = writeln!(s, "{head}\n{rule}");
    for &approach in &opts.approaches {
        for r in runs.iter().filter(|r| r.approach == approach) {
            let _ = write!(
                s,
                "| {} | seed {} | {} |",
                approach.name(),
                r.seed,
                r.eval.table.episodes
            );
            let t = &r.eval.table;
            for m in columns() {
                let ci = m.ci.map(|ci| ci(&t.ci95));
                let _ = write!(s, " {} |", with_interval(m.kind, (m.value)(t), ci));
            }
            s.push('\n');
        }
        let _ = write!(s, "| {} | paper | ≈12 800 |", approach.name());
        for m in columns() {
            let v = m
                .paper_figure(approach)
                .map_or("–".into(), |v| with_interval(m.kind, v, None));
            let _ = write!(s, " {v} |");
        }
        s.push('\n');
    }
    let _ = writeln!(s, "\n## Figures\n");
    for &approach in &opts.approaches {
        let a = approach.name();
        let _ = writeln!(s, "### {a}\n");
        if opts.out.join(a).join("training.png").is_file() {
            let _ = writeln!(
                s,
                "Training curve (all seeds): ![training {a}]({a}/training.png)\n"
            );
        }
        for r in runs.iter().filter(|r| r.approach == approach) {
            let (sel, tried, outcome) = r.showcase;
            let _ = writeln!(
                s,
                "Seed {}: test episode {tried} ({}, {outcome}), trace `{a}/seed{}/trace.csv`\n\n\
                 ![episode {a} seed {}]({a}/seed{}/episode.png)\n",
                r.seed,
                sel.name(),
                r.seed,
                r.seed,
                r.seed
            );
        }
    }
    let _ = writeln!(s, "## Wall time per phase [s]\n");
    let _ = writeln!(
        s,
        "| approach | seed | train | train: env | train: inference | train: update | train: validation | eval | eval steps/s | trace + figure |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for r in runs {
        let p = &r.train.times;
        let _ = writeln!(
            s,
            "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} | {:.0} | {:.2} |",
            r.approach.name(),
            r.seed,
            r.train.wall_s,
            p.env_s,
            p.inference_s,
            p.update_s,
            p.validate_s,
            r.eval_s,
            r.eval.run.timing.env_steps_per_s,
            r.trace_s
        );
    }
    if !notes.is_empty() {
        let _ = writeln!(s, "\n## Notes\n");
        for n in notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    let _ = writeln!(s, "\n## Effective configs\n");
    for (approach, toml) in configs {
        let _ = writeln!(
            s,
            "### {} (`{}/config.toml`; seed k sets run.seed = k)\n\n```toml\n{}```\n",
            approach.name(),
            approach.name(),
            toml
        );
    }
    s
}
