//! `batchsim episode`: record one test episode (docs/MODEL.md §9) of a checkpoint
//! or built-in policy as a CSV trace, optionally with the paper-style
//! multi-panel figure (Figs. 5–6). `--select` picks the first episode of a
//! kind (merge-behind, merge-ahead, saturated, collision).

use crate::cli::EpisodeArgs;
use anyhow::{Context, Result};
use batchsim::eval::trace::{outcome_name, record_episode, write_csv, Select};
use batchsim::pipeline::load_policy;
use std::path::PathBuf;
use std::process::ExitCode;

pub fn run(args: EpisodeArgs) -> Result<ExitCode> {
    let select = Select::parse(&args.select)?;
    // The files a checkpoint or run folder is read from.
    let mut inputs: Vec<PathBuf> = args.common.file.config.iter().cloned().collect();
    if let Some(ck) = &args.policy.checkpoint {
        let dir = if ck.is_dir() {
            ck.clone()
        } else {
            ck.with_file_name("")
        };
        inputs.push(ck.clone());
        for f in ["best.safetensors", "checkpoint.safetensors", "config.toml"] {
            inputs.push(dir.join(f));
        }
    }
    super::refuse_overwrite(&args.out, &inputs, "--out")?;
    if let Some(p) = &args.plot {
        batchsim::report::plots::check_figure_path(p)?;
        super::refuse_overwrite(p, &inputs, "--plot")?;
    }
    batchsim::fsio::create_parent(&args.out)?;
    let (cfg, mut pol) = load_policy(&args.policy.source(), &args.common.source(), args.seed)?;
    let tr = record_episode(&cfg, pol.as_mut(), args.seed, select, args.max_episodes)?;
    write_csv(&tr, &args.out).with_context(|| "writing the trace")?;
    if let Some(p) = &args.plot {
        let title = format!(
            "{} — {}, seed {}, episode {} ({})",
            cfg.run.approach.name(),
            pol.name(),
            args.seed,
            tr.episodes_tried,
            outcome_name(Some(tr.stats.outcome))
        );
        batchsim::report::plots::episode_figure(&tr, &title, p)?;
    }
    let s = &tr.stats;
    let summary = serde_json::json!({
        "trace": args.out,
        "plot": args.plot,
        "select": select.name(),
        "episodes_tried": tr.episodes_tried,
        "steps": s.steps,
        "outcome": outcome_name(Some(s.outcome)),
        "return": s.ret,
        "cost_fuel_usd": s.cost_fuel,
        "cost_electricity_usd": s.cost_elec,
        "cost_combined_usd": s.cost(),
        "mean_abs_jerk": s.mean_abs_jerk,
        "saturated_steps": s.saturated_steps,
        "merge_behind": s.merge_behind,
        "merge_ahead_p1": s.merge_ahead_p1,
        "init_speed": s.init_speed,
        "init_soc": s.init_soc,
        "final_soc": s.final_soc,
    });
    if args.json {
        super::print_json(&summary);
    } else {
        println!(
            "episode {} of seed {} ({}): {} steps, {}, return {:.3}, cost {:.5} USD \
             (fuel {:.5}, electricity {:.5}), {} saturated steps -> {}",
            tr.episodes_tried,
            args.seed,
            select.name(),
            s.steps,
            outcome_name(Some(s.outcome)),
            s.ret,
            s.cost(),
            s.cost_fuel,
            s.cost_elec,
            s.saturated_steps,
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
