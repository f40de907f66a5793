//! `batchsim traffic`: main-road traffic, replayed from a SUMO arrivals file or
//! drawn from a seed, alone or among recorded merging vehicles (`--ego`),
//! written as a SUMO-style trajectory CSV.

use crate::cli::TrafficArgs;
use anyhow::{bail, Context, Result};
use batchsim::mem::Item;
use batchsim::rng::{SeedableRng, Xoshiro256PlusPlus};
use batchsim::traffic::ego_replay::{ego_bytes_for, read_egos, Frame};
use batchsim::traffic::replay::{
    file_lines, read_arrivals, replay_bytes_for, simulate_merging, CsvSink, Source,
};
use std::io::BufWriter;
use std::process::ExitCode;

pub fn run(args: TrafficArgs) -> Result<ExitCode> {
    let cfg = args.common.load()?;
    let inputs: Vec<_> = [&args.arrivals, &args.ego, &args.common.config]
        .into_iter()
        .flatten()
        .cloned()
        .collect();
    super::refuse_overwrite(&args.out, &inputs, "--out")?;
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
    let mut items = vec![need];
    if let Some(p) = &args.ego {
        let what = format!("the merging vehicles of {} (--ego)", p.display());
        items.push(Item::new(what, ego_bytes_for(p)?));
    }
    batchsim::mem::ensure_fits(&items)?;
    let arrivals = match &args.arrivals {
        Some(p) => Some(read_arrivals(p)?),
        None => None,
    };
    let egos = match &args.ego {
        Some(p) => Some(read_egos(p, Frame::of(&cfg))?),
        None => None,
    };
    let names = arrivals
        .as_ref()
        .map(|a| a.iter().map(|x| x.name.clone()).collect())
        .unwrap_or_default();
    batchsim::fsio::create_parent(&args.out)?;
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let ego_names = egos
        .as_ref()
        .map(|e| e.iter().map(|x| x.name.clone()).collect());
    let out = BufWriter::new(file);
    let mut sink = CsvSink::with_egos(out, names, ego_names, cfg.traffic.speed_limit)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let source = match &arrivals {
        Some(a) => Source::Replay(a),
        None => Source::Random(Xoshiro256PlusPlus::seed_from_u64(args.seed)),
    };
    let egos = egos.unwrap_or_default();
    let sim = simulate_merging(&cfg, source, &egos, args.seconds, |s| sink.write(s));
    sink.finish()
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "{} vehicles inserted in {} s{}; trajectories written to {}",
        sim.inserted_at.len(),
        args.seconds,
        if egos.is_empty() {
            String::new()
        } else {
            format!(" among {} merging vehicles", egos.len())
        },
        args.out.display()
    );
    if sim.dropped > 0 {
        eprintln!(
            "note: {} arrivals dropped: traffic.max_queue = {} were already waiting (insertion \
             admits less than traffic.arrival_rate; docs/MODEL.md §2)",
            sim.dropped, cfg.traffic.max_queue
        );
    }
    if sim.full > 0 {
        eprintln!(
            "note: {} insertions waited for a road at traffic.max_vehicles = {}",
            sim.full, cfg.traffic.max_vehicles
        );
    }
    Ok(ExitCode::SUCCESS)
}
