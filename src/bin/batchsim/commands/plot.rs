//! `batchsim plot RUN`: the training curve of a run folder (paper Fig. 4,
//! docs/MODEL.md §9) — undiscounted episodic reward against environment steps,
//! one smoothed curve per `training.csv` (the run's own, or every
//! `*/training.csv` below it for several seeds).

use crate::cli::PlotArgs;
use anyhow::Result;
use std::process::ExitCode;

pub fn run(args: PlotArgs) -> Result<ExitCode> {
    let out = args.out.unwrap_or_else(|| args.run.join("training.png"));
    batchsim::report::plots::check_figure_path(&out)?;
    let used = batchsim::report::curve::plot_run(&args.run, &out)?;
    println!("{} ({} training logs)", out.display(), used.len());
    Ok(ExitCode::SUCCESS)
}
