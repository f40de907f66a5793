//! `batchsim eval`: the paper's Table II (docs/MODEL.md §8) for a trained
//! checkpoint or a built-in policy, as a table beside the paper's own
//! figures or as JSON.

use crate::cli::EvalArgs;
use anyhow::Result;
use batchsim::eval::metrics::METRICS;
use batchsim::eval::{evaluate, EvalOptions, EvalReport};
use batchsim::pipeline::{load_policy, memory, with_threads};
use batchsim::report::format::value;
use batchsim::Config;
use std::process::ExitCode;

pub fn run(args: EvalArgs) -> Result<ExitCode> {
    let (cfg, mut pol) = load_policy(&args.policy.source(), &args.common.source(), args.seed)?;
    let opts = EvalOptions {
        episodes: args.episodes,
        steps: args.steps,
        seed: args.seed,
        envs: args.envs,
        progress: !args.quiet && !args.json,
    };
    batchsim::mem::ensure_fits(&memory::eval(&cfg, args.envs, "--envs"))?;
    if let Some(k) = args.episodes.filter(|&k| k < args.envs as u64) {
        eprintln!(
            "note: --episodes {k} is fewer than --envs {}: the first episodes to finish are the \
             short ones (mostly collisions), so the rates lean towards them; --steps, or many \
             episodes per environment, keep that bias small (docs/MODEL.md §8)",
            args.envs
        );
    }
    let report = with_threads(args.threads, || evaluate(&cfg, pol.as_mut(), &opts))??;
    if args.json {
        super::print_json(&report);
    } else {
        print!("{}", table_text(&report, &cfg));
    }
    Ok(ExitCode::SUCCESS)
}

/// The human-readable Table II.
pub fn table_text(r: &EvalReport, cfg: &Config) -> String {
    use std::fmt::Write;
    let (t, id, time) = (&r.table, &r.run.id, &r.run.timing);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "eval: policy {}, approach {}, seed {}, {} envs, {} threads",
        id.policy, id.approach, id.seed, id.envs, time.threads
    );
    let _ = writeln!(
        s,
        "  {} episodes in {} env steps, {:.2} s ({:.0} steps/s; setup {:.2} s, policy {:.2} s, env {:.2} s)",
        t.episodes,
        t.env_steps,
        time.wall_s,
        time.env_steps_per_s,
        time.setup_s,
        time.policy_s,
        time.env_s
    );
    let _ = writeln!(
        s,
        "  {:<32} {:>12}  {:>25}  {:>8}",
        "metric", "value", "95% CI", "paper"
    );
    for m in &METRICS {
        let Some(ci) = m.ci else { continue };
        let [lo, hi] = ci(&t.ci95);
        let ci = format!("[{}, {}]", value(m.kind, lo), value(m.kind, hi));
        let paper = m
            .paper_figure(cfg.run.approach)
            .map_or_else(|| "-".into(), |x| value(m.kind, x));
        let _ = writeln!(
            s,
            "  {:<32} {:>12}  {:>25}  {:>8}",
            m.label,
            value(m.kind, (m.value)(t)),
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
