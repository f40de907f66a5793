//! `REPORT.md`: the study's report rendered from its [`ReproReport`] (the
//! same numbers as `report.json`): per reward, Table II under each selection
//! rule beside the paper's row, seq-accel without power limits, the paper's
//! findings with verdicts, the figures; then the protocol and the rule.

use super::findings::{Finding, FindingSet};
use super::results::{ApproachRow, Estimate, Protocol, ReproReport, SelectionTable, StudyReport};
use crate::eval::metrics::{metric, Kind};
use crate::report::format::{sig4, value};
use std::fmt::Write as _;

/// Table II's columns in the report, by metric key.
const COLUMNS: [&str; 11] = [
    "saturation_rate",
    "collision_rate",
    "stop_rate",
    "cost_fuel_usd",
    "cost_electricity_usd",
    "cost_combined_usd",
    "avg_jerk",
    "merge_behind_rate",
    "merge_ahead_p1_rate",
    "success_rate",
    "mean_return",
];

/// `mean [lo, hi]` in the metric's units.
fn estimate(kind: Kind, e: &Estimate) -> String {
    match e.ci95 {
        Some([lo, hi]) => format!(
            "{} [{}, {}]",
            value(kind, e.mean),
            value(kind, lo),
            value(kind, hi)
        ),
        None => value(kind, e.mean),
    }
}

fn pct(e: &Option<Estimate>) -> String {
    match e {
        None => "–".into(),
        Some(e) => match e.ci95 {
            Some([lo, hi]) => format!("{:+.1} % [{:+.1}, {:+.1}]", e.mean, lo, hi),
            None => format!("{:+.1} %", e.mean),
        },
    }
}

fn table(s: &mut String, study: &StudyReport, t: &SelectionTable, p: &Protocol) {
    let n = t.rows.first().map_or(0, |r| r.seeds.len());
    let _ = writeln!(
        s,
        "**Reward:** {}. **Selection:** `{}` — {}. **Seeds:** {n} polic{} per approach \
         (of {} trained). **Test:** each policy deterministic for {} environment steps on \
         test seed {} + k (k = its training seed), the same traffic for every approach.\n",
        study.reward,
        t.selection.name(),
        t.selection.description(p),
        if n == 1 { "y" } else { "ies" },
        p.seeds,
        p.eval_steps,
        p.eval_seed
    );
    let heads: Vec<&str> = COLUMNS
        .iter()
        .map(|k| metric(k).map_or(*k, |m| m.heading))
        .collect();
    let _ = writeln!(
        s,
        "| approach | seeds | episodes | {} | cost vs seq-power | jerk vs seq-power |",
        heads.join(" | ")
    );
    let _ = writeln!(s, "|{}", "---|".repeat(COLUMNS.len() + 5));
    for r in &t.rows {
        ours(s, r);
        paper(s, r);
    }
    let _ = writeln!(
        s,
        "\nCells: mean across seeds [Student-t 95 % interval]; rates also pooled over all test \
         episodes with their Wilson 95 % interval (second line). Relative columns: each \
         approach's combined cost and jerk against seq-power's, per seed pair, in %.\n"
    );
}

fn ours(s: &mut String, r: &ApproachRow) {
    let seeds: Vec<String> = r.seeds.iter().map(|k| k.to_string()).collect();
    let mut cells = Vec::new();
    for key in COLUMNS {
        let (Some(m), Some(row)) = (metric(key), r.metrics.iter().find(|x| x.key == key)) else {
            cells.push("–".to_string());
            continue;
        };
        let mut c = estimate(m.kind, &row.across_seeds);
        if let Some(p) = &row.pooled {
            let [lo, hi] = p.wilson95;
            let _ = write!(
                c,
                "<br>pooled {} ({}/{}) [{}, {}]",
                value(Kind::Rate, p.rate),
                p.count,
                p.episodes,
                value(Kind::Rate, lo),
                value(Kind::Rate, hi)
            );
        }
        cells.push(c);
    }
    let _ = writeln!(
        s,
        "| {} | {} | {} | {} | {} | {} |",
        r.approach,
        seeds.join(", "),
        r.episodes,
        cells.join(" | "),
        pct(&r.cost_vs_seq_power_pct),
        pct(&r.jerk_vs_seq_power_pct)
    );
}

fn paper(s: &mut String, r: &ApproachRow) {
    let cells: Vec<String> = COLUMNS
        .iter()
        .map(|key| {
            let m = metric(key);
            let v = r
                .metrics
                .iter()
                .find(|x| x.key == *key)
                .and_then(|x| x.paper);
            match (m, v) {
                (Some(m), Some(v)) => value(m.kind, v),
                _ => "–".into(),
            }
        })
        .collect();
    let rel = match r.approach.as_str() {
        "co-opt" => ("−8 %", "+11 %"),
        "seq-power" => ("0 %", "0 %"),
        _ => ("−8 %", "−11 %"),
    };
    let _ = writeln!(
        s,
        "| *paper* | – | ≈ 12 800 | {} | {} | {} |",
        cells.join(" | "),
        rel.0,
        rel.1
    );
}

fn number(f: &Finding, x: f64) -> String {
    match f.unit.as_str() {
        "%" => format!("{:.3} %", 100.0 * x),
        "pct" => format!("{x:+.1} %"),
        _ => sig4(x),
    }
}

fn measured(f: &Finding) -> String {
    let mut t = number(f, f.value);
    if let Some([lo, hi]) = f.interval {
        let _ = write!(t, " [{}, {}]", number(f, lo), number(f, hi));
    }
    if let Some([lo, hi]) = f.band {
        let _ = write!(t, "; band [{}, {}]", number(f, lo), number(f, hi));
    }
    t
}

fn findings(s: &mut String, sets: &[FindingSet]) {
    let Some(first) = sets.first() else { return };
    let names: Vec<&str> = sets.iter().map(|x| x.selection.name()).collect();
    let _ = writeln!(s, "| claim | paper | {} |", names.join(" | "));
    let _ = writeln!(s, "|---|---|{}", "---|".repeat(sets.len()));
    for (i, f) in first.findings.iter().enumerate() {
        let cells: Vec<String> = sets
            .iter()
            .map(
                |set| match set.findings.iter().find(|g| g.claim == f.claim) {
                    Some(g) => format!("**{}**: {}", g.verdict.text(), measured(g)),
                    None => "–".into(),
                },
            )
            .collect();
        let _ = writeln!(
            s,
            "| {}. {} | {} | {} |",
            i + 1,
            f.claim,
            f.paper,
            cells.join(" | ")
        );
    }
    s.push('\n');
}

fn study(s: &mut String, st: &StudyReport, p: &Protocol) {
    let _ = writeln!(s, "## Study: {}\n", st.label);
    for t in &st.tables {
        let _ = writeln!(s, "### Table II, selection `{}`\n", t.selection.name());
        table(s, st, t, p);
    }
    if !st.no_limits.is_empty() {
        let _ = writeln!(s, "### Seq-accel without power limits\n");
        let _ = writeln!(
            s,
            "The seq-accel policies on the same test traffic with `phev.limits = false`: the \
             demanded acceleration is always achieved. \"Would saturate\": episodes with a step \
             whose demand exceeds the real limits; a_d: the mean demanded acceleration over \
             those steps, beside what the limited powertrain gives.\n"
        );
        let _ = writeln!(
            s,
            "| selection | seeds | collisions without limits | collisions with limits | would saturate | a_d demanded [m/s²] | a with limits [m/s²] |\n|---|---|---|---|---|---|---|"
        );
        for r in &st.no_limits {
            let p = |x: &super::results::Pooled| {
                format!(
                    "{} ({}/{}) [{}, {}]",
                    value(Kind::Rate, x.rate),
                    x.count,
                    x.episodes,
                    value(Kind::Rate, x.wilson95[0]),
                    value(Kind::Rate, x.wilson95[1])
                )
            };
            let seeds: Vec<String> = r.seeds.iter().map(|k| k.to_string()).collect();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.selection.name(),
                seeds.join(", "),
                p(&r.collisions),
                p(&r.collisions_with_limits),
                p(&r.would_saturate),
                sig4(r.accel_demand_mps2),
                sig4(r.accel_limited_mps2)
            );
        }
        s.push('\n');
    }
    let _ = writeln!(s, "### The paper's findings, checked ({})\n", st.label);
    findings(s, &st.findings);
    if !st.figures.is_empty() {
        let _ = writeln!(s, "### Figures ({})\n", st.label);
        for (file, caption) in &st.figures {
            let _ = writeln!(s, "{caption}\n\n![{caption}]({file})\n");
        }
    }
}

/// The whole report.
pub fn render(r: &ReproReport) -> String {
    let p = &r.protocol;
    let mut s = String::from("# batchsim: the paper's study, reproduced\n\n");
    let _ = writeln!(
        s,
        "`{}` — {}, {}; wall time {:.0} s (the runs' training, summed: {:.0} s).\n",
        r.command, r.date, r.cpu, r.wall_s, r.runs_wall_s
    );
    let _ = writeln!(
        s,
        "Protocol: approaches {}; training seeds 0–{} per approach and reward, {} training \
         steps each; every policy tested deterministically for {} environment steps ({} \
         parallel environments) on test seed {} + k for training seed k — the same traffic \
         for every approach and reward, so approaches compare seed by seed. The paper \
         trained each approach twice and tested one policy for 1M steps (≈ 12 800 episodes).\n",
        p.approaches.join(", "),
        p.seeds.saturating_sub(1),
        p.train_steps,
        p.eval_steps,
        p.eval_envs,
        p.eval_seed
    );
    for st in &r.studies {
        study(&mut s, st, p);
    }
    if !r.notes.is_empty() {
        let _ = writeln!(s, "## Notes\n");
        for n in &r.notes {
            let _ = writeln!(s, "- {n}");
        }
        s.push('\n');
    }
    let _ = writeln!(s, "## How the verdicts are reached\n");
    for line in &r.verdict_rule {
        let _ = writeln!(s, "- {line}");
    }
    s
}
