//! `batchsim eval`: the paper's Table II (docs/MODEL.md §8) for a trained
//! checkpoint or a built-in policy, as a table beside the paper's own
//! figures or as JSON. Also the policy-choice options shared with
//! `batchsim episode`.

use crate::cli::CommonArgs;
use crate::eval::{evaluate, paper_figure, EvalOptions, EvalReport};
use crate::policy::{self, BaselinePolicy, Policy};
use crate::Config;
use anyhow::{Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Which policy to run: a trained checkpoint or a built-in one.
#[derive(Debug, Clone, Args)]
#[group(required = true, multiple = false)]
pub struct PolicyArgs {
    /// Trained actor: a run folder or a checkpoint file (the run folder's config.toml is the base config unless --config is given).
    #[arg(long, value_name = "RUN_OR_FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Built-in policy: idm, constant:A (A in m/s²) or random.
    #[arg(long, value_name = "NAME")]
    pub policy: Option<String>,
}

impl PolicyArgs {
    /// The effective config and the policy. The config.toml of the
    /// checkpoint's run folder is its base config (then --set / --approach).
    pub fn load(&self, common: &CommonArgs, seed: u64) -> Result<(Config, Box<dyn Policy>)> {
        let mut common = common.clone();
        if let Some(ck) = &self.checkpoint {
            // A run folder, its checkpoint, or a kept copy in its checkpoints/.
            let run_dir = if ck.is_dir() {
                Some(ck.as_path())
            } else {
                ck.parent().map(|p| match (p.file_name(), p.parent()) {
                    (Some(n), Some(up)) if n == "checkpoints" => up,
                    _ => p,
                })
            };
            let run_cfg = run_dir.map(|d| d.join("config.toml"));
            if let Some(run_cfg) = run_cfg.filter(|p| common.config.is_none() && p.is_file()) {
                common.config = Some(run_cfg);
            }
        }
        let cfg = super::load_config(&common)?;
        let pol: Box<dyn Policy> = match (&self.checkpoint, &self.policy) {
            (Some(ck), _) => policy::from_checkpoint(ck, &cfg)
                .with_context(|| format!("loading checkpoint {}", ck.display()))?,
            (None, Some(name)) => Box::new(BaselinePolicy::new(name, &cfg, seed)?),
            (None, None) => anyhow::bail!("give --checkpoint RUN_OR_FILE or --policy NAME"),
        };
        Ok((cfg, pol))
    }
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// Stop after this many finished episodes (instead of --steps).
    #[arg(long, conflicts_with = "steps")]
    pub episodes: Option<u64>,
    /// Environment steps of the test run (paper: 1 000 000).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// Seed of the test environments.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Parallel environments.
    #[arg(long, default_value_t = 256)]
    pub envs: usize,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(args: EvalArgs) -> Result<ExitCode> {
    let (cfg, mut pol) = args.policy.load(&args.common, args.seed)?;
    let opts = EvalOptions {
        episodes: args.episodes,
        steps: args.steps,
        seed: args.seed,
        envs: args.envs,
        progress: !args.quiet && !args.json,
    };
    let report = super::with_threads(args.threads, || evaluate(&cfg, pol.as_mut(), &opts))??;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report.to_json())?);
    } else {
        print!("{}", table_text(&report, &cfg));
    }
    Ok(ExitCode::SUCCESS)
}

/// Format a value of a metric (rates in %).
pub fn fmt_value(is_rate: bool, x: f64) -> String {
    if is_rate {
        format!("{:.2} %", 100.0 * x)
    } else if x.abs() < 0.1 && x != 0.0 {
        format!("{x:.4}")
    } else {
        format!("{x:.3}")
    }
}

/// The human-readable Table II.
pub fn table_text(r: &EvalReport, cfg: &Config) -> String {
    use std::fmt::Write;
    let t = &r.table;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "eval: policy {}, approach {}, seed {}, {} envs, {} threads",
        r.run.policy, r.run.approach, r.run.seed, r.run.envs, r.run.threads
    );
    let _ = writeln!(
        s,
        "  {} episodes in {} env steps, {:.2} s ({:.0} steps/s; setup {:.2} s, policy {:.2} s, env {:.2} s)",
        t.episodes,
        t.env_steps,
        r.run.wall_s,
        r.run.env_steps_per_s,
        r.run.setup_s,
        r.run.policy_s,
        r.run.env_s
    );
    let _ = writeln!(
        s,
        "  {:<32} {:>12}  {:>25}  {:>8}",
        "metric", "value", "95% CI", "paper"
    );
    for row in t.rows() {
        let ci = format!(
            "[{}, {}]",
            fmt_value(row.is_rate, row.ci[0]),
            fmt_value(row.is_rate, row.ci[1])
        );
        let paper = paper_figure(cfg.run.approach, row.key)
            .map(|x| fmt_value(row.is_rate, x))
            .unwrap_or_else(|| "-".into());
        let _ = writeln!(
            s,
            "  {:<32} {:>12}  {:>25}  {:>8}",
            row.label,
            fmt_value(row.is_rate, row.value),
            ci,
            paper
        );
    }
    let c = &t.counts;
    let _ = writeln!(
        s,
        "  counts: success {} + collision {} + stop {} + truncated {} = {}",
        c.success, c.collision, c.stop, c.truncated, t.episodes
    );
    s
}

/// Write `report` as pretty JSON to `path`.
pub fn write_json(report: &EvalReport, path: &Path) -> Result<()> {
    std::fs::write(
        path,
        serde_json::to_string_pretty(&report.to_json())? + "\n",
    )
    .with_context(|| format!("writing {}", path.display()))
}
