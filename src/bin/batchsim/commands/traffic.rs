//! `batchsim traffic`: main-road traffic alone, replayed from a SUMO arrivals
//! file or drawn from a seed, written as a SUMO-style trajectory CSV.

use crate::cli::TrafficArgs;
use anyhow::{bail, Context, Result};
use batchsim::mem::Item;
use batchsim::rng::{SeedableRng, Xoshiro256PlusPlus};
use batchsim::traffic::replay::{
    file_lines, read_arrivals, replay_bytes_for, simulate, CsvSink, Source,
};
use std::io::BufWriter;
use std::process::ExitCode;

pub fn run(args: TrafficArgs) -> Result<ExitCode> {
    let cfg = args.common.load()?;
    if !(args.seconds.is_finite() && args.seconds >= 0.0) {
        bail!(
            "--seconds must be a finite number ≥ 0, got {}",
            args.seconds
        );
    }
    // At most one vehicle is created per step; a replay holds its rows.
    let steps = (args.seconds / cfg.run.dt).round() as u64;
    let need = match &args.arrivals {
        Some(p) => {
            let (len, rows) = file_lines(p)?;
            let what = format!("{rows} arrival rows of {} (--arrivals)", p.display());
            Item::new(what, replay_bytes_for(len, rows))
        }
        None => Item::new(
            format!("a record per created vehicle, {steps} steps (--seconds)"),
            steps.saturating_mul(8),
        ),
    };
    batchsim::mem::ensure_fits(&[need])?;
    let arrivals = match &args.arrivals {
        Some(p) => Some(read_arrivals(p)?),
        None => None,
    };
    let names = arrivals
        .as_ref()
        .map(|a| a.iter().map(|x| x.name.clone()).collect())
        .unwrap_or_default();
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let mut sink = CsvSink::new(BufWriter::new(file), names, cfg.traffic.speed_limit)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let source = match &arrivals {
        Some(a) => Source::Replay(a),
        None => Source::Random(Xoshiro256PlusPlus::seed_from_u64(args.seed)),
    };
    let inserted = simulate(&cfg, source, args.seconds, |s| sink.write(s));
    sink.finish()
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "{} vehicles inserted in {} s; trajectories written to {}",
        inserted.len(),
        args.seconds,
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
