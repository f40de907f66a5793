//! `batchsim report DIR`: aggregate a sweep's finished runs into a markdown
//! table (stdout or `--out FILE.md`), `DIR/report.csv`, or JSON (`--json`).

use crate::cli::ReportArgs;
use anyhow::Result;
use batchsim::sweep::report::{collect, planned_from_dir, Planned};
use batchsim::sweep::Plan;
use std::process::ExitCode;

pub fn run(args: ReportArgs) -> Result<ExitCode> {
    let planned: Option<Vec<Planned>> = match &args.plan {
        Some(p) => Some(
            Plan::from_file(p)?
                .expand()?
                .into_iter()
                .map(|r| Planned {
                    id: r.id,
                    approach: r.approach.name().into(),
                    seed: r.seed,
                    axes: r.axes,
                })
                .collect(),
        ),
        None => planned_from_dir(&args.dir)?,
    };
    let report = collect(&args.dir, planned.as_deref())?;
    anyhow::ensure!(
        planned.is_some() || !report.groups.is_empty() || !report.failed.is_empty(),
        "{} is not a sweep folder: it has no runs.json and no run folder of a sweep (give the \
         folder `batchsim sweep --out` wrote, or its plan with --plan)",
        args.dir.display()
    );
    if planned.is_none() {
        eprintln!(
            "note: no runs.json in {} and no --plan: missing runs cannot be listed",
            args.dir.display()
        );
    }
    let csv = args.dir.join("report.csv");
    batchsim::fsio::write_atomic(&csv, report.to_csv().as_bytes())?;
    if args.json {
        super::print_json(&report.to_json());
    } else if args.out.is_none() {
        print!("{}", report.to_markdown());
    }
    if let Some(md) = &args.out {
        batchsim::fsio::create_parent(md)?;
        batchsim::fsio::write_atomic(md, report.to_markdown().as_bytes())?;
        eprintln!("wrote {} and {}", md.display(), csv.display());
    }
    Ok(ExitCode::SUCCESS)
}
