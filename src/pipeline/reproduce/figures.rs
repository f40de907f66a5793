//! The study's figures (docs/MODEL.md §9), in `OUT/figures/`: per reward, the
//! paper's Fig. 4 for every approach (mean and range across training seeds
//! of the episodic reward, and the near-miss term apart when the reward has
//! one); Fig. 5, a co-opt test episode that merges behind the initial first
//! follower (and one that merges ahead, as the paper's own Fig. 5 shows);
//! Fig. 6, a seq-accel test episode that merges behind and saturates the
//! power limits. The episodes come from the first training seed's validated
//! best policy on its test traffic.

use super::executor::{test_options, LoadFn};
use super::results::ReproReport;
use super::ReproduceOptions;
use crate::eval::trace::{outcome_name, record_episode, write_csv, Kind, Select};
use crate::report::bands::{band_figure, Band};
use crate::report::plots::episode_figure;
use crate::sweep::plan::RunSpec;
use crate::Approach;
use std::path::Path;

/// Episodes tried to find a showcase episode.
const MAX_EPISODES: u64 = 3000;

/// Draw every figure into `opts.out/figures` and list them in `report`;
/// returns notes on what could not be drawn.
pub fn draw(
    report: &mut ReproReport,
    opts: &ReproduceOptions,
    runs: &[RunSpec],
    runs_dir: &Path,
    load: LoadFn<'_>,
) -> Vec<String> {
    let mut notes = Vec::new();
    for study in &mut report.studies {
        let w = study.w_gap;
        let tag = if w == 0.0 { "paper" } else { "default" };
        let of_study: Vec<&RunSpec> = runs.iter().filter(|r| r.config.reward.w_gap == w).collect();
        let fig4 = format!("figures/fig4-{tag}.png");
        match training_curves(&of_study, opts, runs_dir, w, &opts.out.join(&fig4)) {
            Ok(()) => study.figures.push((
                fig4,
                format!(
                    "Fig. 4 ({}): undiscounted episodic reward during training, mean over the \
                     training seeds (line) and their range (band), each seed smoothed{}",
                    study.label,
                    if w > 0.0 {
                        "; dashed: the near-miss term's part of it"
                    } else {
                        ""
                    }
                ),
            )),
            Err(e) => notes.push(format!("{}: no Fig. 4: {e}", study.label)),
        }
        let shows = [
            (Approach::CoOpt, "fig5", &[Kind::MergeBehind][..], "Fig. 5: a co-opt test episode that merges behind the initial first follower"),
            (Approach::CoOpt, "fig5-ahead", &[Kind::MergeAhead][..], "Fig. 5 as in the paper: a co-opt test episode that merges ahead"),
            (Approach::SeqAccel, "fig6", &[Kind::MergeBehind, Kind::Saturated][..], "Fig. 6: a seq-accel test episode that merges behind and saturates the power limits (a_d: the demanded acceleration)"),
        ];
        for (approach, name, kinds, caption) in shows {
            let Some(spec) = of_study.iter().find(|r| r.approach == approach) else {
                continue;
            };
            let file = format!("figures/{name}-{tag}.png");
            match episode(spec, runs_dir, Select::of(kinds), &opts.out, &file, load) {
                Ok(what) => study
                    .figures
                    .push((file, format!("{caption} ({}; {what})", study.label))),
                Err(e) => notes.push(format!("{}: no {name}: {e}", study.label)),
            }
        }
    }
    notes
}

/// Fig. 4 of one reward: one band per approach.
fn training_curves(
    runs: &[&RunSpec],
    opts: &ReproduceOptions,
    runs_dir: &Path,
    w_gap: f64,
    out: &Path,
) -> crate::Result<()> {
    let mut bands = Vec::new();
    let mut dashed = Vec::new();
    for &a in &opts.approaches {
        let csvs: Vec<_> = runs
            .iter()
            .filter(|r| r.approach == a)
            .map(|r| runs_dir.join(&r.id).join("training.csv"))
            .collect();
        if csvs.is_empty() {
            continue;
        }
        bands.push(Band::read(a.name(), &csvs, "episodic_reward")?);
        if w_gap > 0.0 {
            let label = format!("{} near-miss term", a.name());
            dashed.push(Band::read(&label, &csvs, "near_miss_reward")?);
        }
    }
    let title = format!(
        "Training, {} seeds per approach, {} steps",
        opts.seeds, opts.steps
    );
    band_figure(&bands, &dashed, &title, out)
}

/// A showcase episode of `spec`'s validated best policy on its test
/// traffic: trace CSV beside the figure; returns what was found.
fn episode(
    spec: &RunSpec,
    runs_dir: &Path,
    select: Select,
    out: &Path,
    file: &str,
    load: LoadFn<'_>,
) -> crate::Result<String> {
    let dir = runs_dir.join(&spec.id);
    let best = dir.join(crate::sac::validation::BEST);
    let ck = if best.is_file() {
        best
    } else {
        dir.join(crate::sac::trainer::CHECKPOINT)
    };
    let mut policy = load(&ck, &spec.config)?;
    let seed = test_options(spec).seed;
    let tr = record_episode(&spec.config, policy.as_mut(), seed, select, MAX_EPISODES)?;
    let png = out.join(file);
    write_csv(&tr, &png.with_extension("csv"))?;
    let what = format!(
        "seed {}, test episode {} of test seed {seed}, {}",
        spec.seed,
        tr.episodes_tried,
        outcome_name(Some(tr.stats.outcome))
    );
    let title = format!("{} — {what}", spec.approach.name());
    episode_figure(&tr, &title, &png)?;
    Ok(what)
}
