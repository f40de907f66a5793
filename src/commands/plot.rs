//! `batchsim plot RUN`: the training curve of a run folder (paper Fig. 4,
//! docs/MODEL.md §9) — undiscounted episodic reward against environment steps,
//! one smoothed curve per `training.csv` (the run's own, or every
//! `*/training.csv` below it for several seeds).

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run folder (or a folder of run folders).
    pub run: PathBuf,
    /// Output figure (PNG, or SVG when the name ends in .svg); default RUN/training.png.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn run(args: PlotArgs) -> Result<ExitCode> {
    let out = args.out.unwrap_or_else(|| args.run.join("training.png"));
    let used = crate::report::curve::plot_run(&args.run, &out)?;
    println!("{} ({} training logs)", out.display(), used.len());
    Ok(ExitCode::SUCCESS)
}
