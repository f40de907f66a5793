//! Command-line interface: every argument struct of every subcommand, in
//! one place. The library never sees these types: each command turns its
//! arguments into the library's typed options.

mod values;

use batchsim::pipeline::policy::{ConfigSource, PolicySource};
use batchsim::{Approach, Config};
use clap::{Args, CommandFactory, FromArgMatches, Parser, Subcommand};
use std::path::PathBuf;
pub use values::{ApproachArg, BackendArg, Schedule};

/// batchsim — batched on-ramp merging + PHEV power split, with SAC.
#[derive(Debug, Parser)]
#[command(name = "batchsim", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

impl Cli {
    /// Parse the process's arguments (clap exits with 2 on bad ones). Every
    /// option taking a value accepts one that starts with `-` and a digit,
    /// so that `--envs -1` gets the value's own message ("invalid digit"),
    /// `--set` a negative number, instead of "unexpected argument '-1'".
    pub fn parse_args() -> Self {
        fn negatives(c: clap::Command) -> clap::Command {
            c.mut_args(|a| {
                if a.get_action().takes_values() {
                    a.allow_negative_numbers(true)
                } else {
                    a
                }
            })
            .mut_subcommands(negatives)
        }
        let matches = negatives(Self::command()).get_matches();
        Self::from_arg_matches(&matches).unwrap_or_else(|e| e.exit())
    }
}

/// The config options of every command that reads a config.
#[derive(Debug, Clone, Args, Default)]
pub struct ConfigFileArgs {
    /// TOML config file (missing keys take the built-in defaults, configs/default.toml).
    #[arg(long, value_name = "FILE", global = true)]
    pub config: Option<PathBuf>,
    /// Override one config value, e.g. `--set phev.mass=1700` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE", global = true)]
    pub sets: Vec<String>,
}

impl ConfigFileArgs {
    /// How the command's config is assembled (its own `run.approach`).
    pub fn source(&self) -> ConfigSource {
        ConfigSource {
            file: self.config.clone(),
            sets: self.sets.clone(),
            approach: None,
        }
    }

    /// The effective, validated config.
    pub fn load(&self) -> batchsim::Result<Config> {
        self.source().load()
    }
}

/// The options of the commands whose work depends on the approach: the
/// config's plus `--approach` (`vehicle` and `traffic` take only the
/// config's: the demand flag, or nothing, chooses their path).
#[derive(Debug, Clone, Args, Default)]
pub struct CommonArgs {
    #[command(flatten)]
    pub file: ConfigFileArgs,
    /// Approach (default: run.approach = co-opt).
    #[arg(long, value_enum, global = true)]
    pub approach: Option<ApproachArg>,
}

impl CommonArgs {
    /// How the command's config is assembled.
    pub fn source(&self) -> ConfigSource {
        ConfigSource {
            approach: self.approach.map(Approach::from),
            ..self.file.source()
        }
    }

    /// The effective, validated config.
    pub fn load(&self) -> batchsim::Result<Config> {
        self.source().load()
    }
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the effective config as TOML.
    Config(ConfigArgs),
    /// What the powertrain does for one demand at one speed.
    Vehicle(VehicleArgs),
    /// Run main-road traffic alone and write its trajectories (SUMO's columns).
    Traffic(TrafficArgs),
    /// Train SAC on the merge environment (default: co-opt, 1M steps).
    Train(TrainArgs),
    /// Throughput benchmarks (`bench env`, `bench sac`).
    Bench(BenchArgs),
    /// Run (one shard of) a sweep plan, or list its runs (docs/SWEEPS.md).
    Sweep(SweepArgs),
    /// Aggregate a sweep's finished runs: mean and 95 % interval across seeds.
    Report(ReportArgs),
    /// Table II metrics of a checkpoint or built-in policy over test episodes.
    Eval(EvalArgs),
    /// Record one test episode as a CSV trace (and figure).
    Episode(EpisodeArgs),
    /// Training-curve figure of a run folder (or of several runs below it).
    Plot(PlotArgs),
    /// Train, evaluate and report every approach and seed into one folder.
    Reproduce(ReproduceArgs),
}

#[derive(Debug, Args)]
pub struct ConfigArgs {
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Parallel environments (default: run.envs = 256).
    #[arg(long)]
    pub envs: Option<usize>,
    /// Environment steps (default: run.steps = 1 000 000).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Run seed (default: run.seed = 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Update backend.
    #[arg(long, value_enum, default_value_t = BackendArg::Fused)]
    pub backend: BackendArg,
    /// Run folder (default: runs/<approach>-seed<seed>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Continue from the run folder's last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Gradient updates per environment step (default: sac.updates_per_step = 1).
    #[arg(long)]
    pub updates_per_step: Option<f64>,
    /// Environment steps between checkpoints (0 = only the final one).
    #[arg(long, default_value_t = 100_000)]
    pub checkpoint_every: u64,
    /// Also keep a copy of every interval checkpoint as
    /// `checkpoints/step-<env step>.safetensors` in the run folder.
    #[arg(long)]
    pub keep_checkpoints: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub target: BenchTarget,
}

#[derive(Debug, Subcommand)]
pub enum BenchTarget {
    /// Merge env-steps per second of the batched environment under a built-in policy.
    Env(BenchEnvArgs),
    /// Time one SAC update (fused vs candle, same run) and batched inference.
    Sac(BenchSacArgs),
}

#[derive(Debug, Args)]
pub struct BenchEnvArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Number of environments.
    #[arg(long, default_value_t = 4096)]
    pub envs: usize,
    /// Wall-clock seconds of stepping (after the initial traffic fill).
    #[arg(long, default_value_t = 5.0, conflicts_with = "steps")]
    pub seconds: f64,
    /// Instead of --seconds: run exactly this many env-steps (rounded up to whole batches).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Policy: constant:A, random or idm.
    #[arg(long, default_value = "constant:0")]
    pub policy: String,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Order of work: `lockstep` steps every environment once per batch,
    /// with the policy over the whole batch (what a learner's network
    /// needs); `blocks` runs many steps of each block of environments in one
    /// task, policy included, while its columns stay in cache (row-wise
    /// policies only: constant:A, idm; the same results); `auto` is `blocks`
    /// where the policy allows it.
    #[arg(long, value_enum, default_value_t = Schedule::Auto)]
    pub schedule: Schedule,
    /// Also split the step's time by phase (powertrain, traffic, observe,
    /// buffer, reset) in a second, instrumented pass as long as the first.
    #[arg(long)]
    pub phases: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Options of `bench sac`.
#[derive(Debug, Args)]
pub struct BenchSacArgs {
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Timed updates per path (the candle path runs a quarter, at least 20).
    #[arg(long, default_value_t = 400)]
    pub iters: usize,
    /// Time the networks with the input batch norm on (`sac.batch_norm = true`).
    #[arg(long)]
    pub batch_norm: bool,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// `vehicle`: the demand options take negative values in any float syntax
/// (`--accel -3e-05`), hence `allow_hyphen_values`.
#[derive(Debug, Args)]
pub struct VehicleArgs {
    #[command(flatten)]
    pub common: ConfigFileArgs,
    /// Vehicle speed [m/s].
    #[arg(long, allow_hyphen_values = true)]
    pub speed: f64,
    /// Acceleration demand [m/s²] (inverse dynamics + blended CD, as seq-accel).
    #[arg(long, allow_hyphen_values = true, conflicts_with_all = ["power", "engine", "combined"])]
    pub accel: Option<f64>,
    /// Power demand P_d [W] (blended CD, as seq-power).
    #[arg(long, allow_hyphen_values = true, conflicts_with_all = ["engine", "combined"])]
    pub power: Option<f64>,
    /// Engine power P_eng [W] (co-opt split, with --combined).
    #[arg(long, allow_hyphen_values = true, requires = "combined")]
    pub engine: Option<f64>,
    /// Combined motor-generator + brake power P_cb [W] (co-opt, with --engine).
    #[arg(long, allow_hyphen_values = true, requires = "engine")]
    pub combined: Option<f64>,
    /// Battery state of charge [0, 1].
    #[arg(long, allow_hyphen_values = true, default_value_t = 0.6)]
    pub soc: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TrafficArgs {
    #[command(flatten)]
    pub common: ConfigFileArgs,
    /// Arrivals CSV (columns id, t_created, speed_factor) to replay; drawn from --seed when omitted.
    #[arg(long, value_name = "FILE")]
    pub arrivals: Option<PathBuf>,
    /// Merging vehicles to replay among them: a trajectories CSV, plain or gzip, with
    /// columns t, id, d, v (its rows with ego = 1 where that column exists); times on the
    /// run.dt grid, positions d from −geometry.ramp_length to geometry.main_end.
    #[arg(long, value_name = "FILE")]
    pub ego: Option<PathBuf>,
    /// Seed for drawn arrivals.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated duration [s].
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Output trajectory CSV (t,id,d,v,a,...; with --ego an ego column, 1 on merging vehicles).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Sweep plan (TOML; see configs/sweeps/).
    pub plan: PathBuf,
    /// Print every run with its id and settings instead of running.
    #[arg(long)]
    pub list: bool,
    /// With --list: print JSON.
    #[arg(long, requires = "list")]
    pub json: bool,
    /// Output folder: one sub-folder per run, shared by all shards.
    #[arg(long, value_name = "DIR", conflicts_with = "list")]
    pub out: Option<PathBuf>,
    /// Run only shard K of N, 0-based (runs with index i mod N == K).
    /// Default: from SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX, else all runs.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Shard count N for JOB_COMPLETION_INDEX (else BATCHSIM_SHARDS).
    #[arg(long, value_name = "N", conflicts_with = "shard")]
    pub shards: Option<usize>,
    /// Runs executed concurrently in this process.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Worker threads in total, split between the jobs (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Resume an incomplete run folder from its checkpoint instead of redoing it
    /// (a sweep stopped by SIGTERM or Ctrl-C continues where it stopped).
    #[arg(long)]
    pub resume_incomplete: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A sweep's output folder.
    pub dir: PathBuf,
    /// Print JSON instead of markdown.
    #[arg(long)]
    pub json: bool,
    /// Write the markdown table to FILE.md (instead of stdout).
    #[arg(long, value_name = "FILE.md")]
    pub out: Option<PathBuf>,
    /// The plan, to list missing runs (default: DIR/runs.json written by `sweep`).
    #[arg(long, value_name = "PLAN")]
    pub plan: Option<PathBuf>,
}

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
    /// The policy these arguments name.
    pub fn source(&self) -> PolicySource {
        match (&self.checkpoint, &self.policy) {
            (Some(ck), _) => PolicySource::Checkpoint(ck.clone()),
            (None, Some(name)) => PolicySource::Builtin(name.clone()),
            // clap's group makes one of the two required.
            (None, None) => unreachable!("clap requires --checkpoint or --policy"),
        }
    }
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// Stop after this many finished episodes (instead of --steps): the first to finish, so
    /// with few per environment the short ones (mostly collisions) are over-represented.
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

#[derive(Debug, Args)]
pub struct EpisodeArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// Seed of the environment (the same as `eval --seed` for its environment 0).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output trace CSV.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Also draw the episode figure (PNG, or SVG when the name ends in .svg).
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Which episode: any, or one or more of merge-behind, merge-ahead,
    /// saturated, collision joined by commas (all must hold), e.g.
    /// `--select merge-behind,saturated`.
    #[arg(long, default_value = "any")]
    pub select: String,
    /// Give up after this many episodes without a match.
    #[arg(long, default_value_t = 1000)]
    pub max_episodes: u64,
    /// Print a JSON summary instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run folder (or a folder of run folders).
    pub run: PathBuf,
    /// Output figure (PNG, or SVG when the name ends in .svg); default RUN/training.png.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub common: ConfigFileArgs,
    /// Run only this approach (default: all three; the config's run.approach is not used,
    /// every run of the study sets its own).
    #[arg(long, value_enum)]
    pub approach: Option<ApproachArg>,
    /// Training seeds per approach and reward (the paper trained each approach twice).
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    /// Training budget per run [env steps] (paper: 1 000 000).
    #[arg(long, default_value_t = 1_000_000)]
    pub steps: u64,
    /// Test budget per run and checkpoint [env steps] (paper: 1 000 000).
    #[arg(long, default_value_t = 1_000_000)]
    pub eval_steps: u64,
    /// Seed of the test traffic of training seed 0 (seed k uses this + k).
    #[arg(long, default_value_t = 1000)]
    pub eval_seed: u64,
    /// Run only shard K of N, 0-based, as `sweep --shard` does (default: from
    /// SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX, else all runs). The report
    /// is written by whichever process finds every run complete.
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Runs trained at once in this process.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Worker threads in total, split between the jobs (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Output folder (runs/, REPORT.md, report.json, figures/).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Resume an incomplete run folder from its checkpoint instead of redoing it
    /// (a study stopped by SIGTERM or Ctrl-C continues where it stopped).
    #[arg(long)]
    pub resume_incomplete: bool,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}
