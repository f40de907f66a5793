//! Command-line interface: one clap struct per subcommand.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

/// batchsim — batched on-ramp merging + PHEV power split, with SAC.
#[derive(Debug, Parser)]
#[command(name = "batchsim", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Options every command takes.
#[derive(Debug, Clone, Args, Default)]
pub struct CommonArgs {
    /// TOML config file (missing keys take the built-in paper defaults).
    #[arg(long, value_name = "FILE", global = true)]
    pub config: Option<PathBuf>,
    /// Override one config value, e.g. `--set phev.mass=1700` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE", global = true)]
    pub sets: Vec<String>,
    /// Approach: co-opt, seq-power or seq-accel (default: run.approach = co-opt).
    #[arg(long, value_name = "APPROACH", global = true)]
    pub approach: Option<String>,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print the effective config as TOML.
    Config(ConfigArgs),
    /// What the powertrain does for one demand at one speed.
    Vehicle(VehicleArgs),
    /// Run main-road traffic alone and write its trajectories (SUMO's columns).
    Traffic(TrafficArgs),
    /// Throughput benchmarks (`bench env`, `bench sac`).
    Bench(BenchArgs),
    /// Table II metrics of a checkpoint or built-in policy over test episodes.
    Eval(crate::commands::eval::EvalArgs),
    /// Record one test episode as a CSV trace (and figure).
    Episode(crate::commands::episode::EpisodeArgs),
    /// Training-curve figure of a run folder (or of several runs below it).
    Plot(crate::commands::plot::PlotArgs),
    /// Train, evaluate and report every approach and seed into one folder.
    Reproduce(crate::commands::reproduce::ReproduceArgs),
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
}

#[derive(Debug, Args)]
pub struct BenchEnvArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Number of environments.
    #[arg(long, default_value_t = 4096)]
    pub envs: usize,
    /// Wall-clock seconds of stepping (after the initial traffic fill).
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Policy: constant:A, random or idm.
    #[arg(long, default_value = "constant:0")]
    pub policy: String,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct ConfigArgs {
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, Args)]
pub struct VehicleArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Vehicle speed [m/s].
    #[arg(long, allow_negative_numbers = true)]
    pub speed: f64,
    /// Acceleration demand [m/s²] (inverse dynamics + blended CD, as seq-accel).
    #[arg(long, allow_negative_numbers = true, conflicts_with_all = ["power", "engine", "combined"])]
    pub accel: Option<f64>,
    /// Power demand P_d [W] (blended CD, as seq-power).
    #[arg(long, allow_negative_numbers = true, conflicts_with_all = ["engine", "combined"])]
    pub power: Option<f64>,
    /// Engine power P_eng [W] (co-opt split, with --combined).
    #[arg(long, allow_negative_numbers = true, requires = "combined")]
    pub engine: Option<f64>,
    /// Combined motor-generator + brake power P_cb [W] (co-opt, with --engine).
    #[arg(long, allow_negative_numbers = true, requires = "engine")]
    pub combined: Option<f64>,
    /// Battery state of charge [0, 1].
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.6)]
    pub soc: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct TrafficArgs {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Arrivals CSV (columns id, t_created, speed_factor) to replay; drawn from --seed when omitted.
    #[arg(long, value_name = "FILE")]
    pub arrivals: Option<PathBuf>,
    /// Seed for drawn arrivals.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulated duration [s].
    #[arg(long, default_value_t = 120.0)]
    pub seconds: f64,
    /// Output trajectory CSV (t,id,d,v,a,...).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}
