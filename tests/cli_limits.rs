//! Bad counts and budgets on the command line exit 2 at once, naming the
//! option and what is allowed, before anything is trained or written: a
//! thread count no machine has, runs of zero length, an evaluation budget of
//! zero, a seed the study's plan cannot store, a folder that is not a
//! sweep, a figure file in a format that is not drawn, and an output path
//! through a file (missing folders of an output are made); no output is
//! written over the command's own inputs or over a trained run.

mod common;

use std::process::{Command, Output};
use std::time::Instant;

fn batchsim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_batchsim"))
        .args(args)
        .output()
        .expect("run batchsim")
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Each case exits 2 within a few seconds with every needle in its message.
fn refused(cases: &[(Vec<&str>, Vec<&str>)]) {
    for (args, needles) in cases {
        let t = Instant::now();
        let o = batchsim(args);
        let wall = t.elapsed().as_secs_f64();
        let msg = text(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {msg}");
        for n in needles {
            assert!(msg.contains(n), "{args:?}: no {n:?} in {msg}");
        }
        assert!(wall < 10.0, "{args:?} took {wall:.1} s");
    }
}

#[test]
fn counts_and_budgets_out_of_range_exit_2_at_once() {
    let d = common::tmp("cli-limits", "counts");
    let out = d.join("out");
    let o = out.to_str().unwrap();
    refused(&[
        (
            vec![
                "eval",
                "--policy",
                "idm",
                "--steps",
                "100",
                "--threads",
                "5000",
            ],
            vec!["threads", "5000", "1024"],
        ),
        (
            vec!["train", "--steps", "100", "--threads", "99999", "--out", o],
            vec!["threads", "99999"],
        ),
        (
            vec!["bench", "env", "--envs", "64", "--steps", "0"],
            vec!["--steps", "≥ 1"],
        ),
        (vec!["bench", "sac", "--iters", "0"], vec!["--iters", "≥ 1"]),
        (
            vec!["bench", "env", "--steps", "10", "--seconds", "1"],
            vec!["--steps", "--seconds"],
        ),
        (
            vec![
                "episode",
                "--policy",
                "idm",
                "--max-episodes",
                "0",
                "--out",
                o,
            ],
            vec!["--max-episodes", "≥ 1"],
        ),
        (
            vec!["train", "--steps", "0", "--out", o],
            vec!["run.steps", "allowed"],
        ),
        (
            vec!["reproduce", "--seeds", "1", "--eval-steps", "0", "--out", o],
            vec!["--eval-steps", "≥ 1"],
        ),
        (
            vec![
                "reproduce",
                "--seeds",
                "1",
                "--eval-seed",
                "9223372036854775808",
                "--out",
                o,
            ],
            vec!["--eval-seed", "9223372036854775807"],
        ),
    ]);
    assert!(!out.exists(), "a refused command wrote {}", out.display());
}

#[test]
fn negative_values_and_options_a_command_does_not_use_are_refused() {
    refused(&[
        // The value's own message, not clap's "unexpected argument '-1'".
        (
            vec!["bench", "env", "--envs", "-1"],
            vec!["invalid value '-1'", "--envs"],
        ),
        (
            vec!["eval", "--policy", "idm", "--seed", "-3"],
            vec!["invalid value '-3'", "--seed"],
        ),
        // vehicle and traffic do not depend on the approach.
        (
            vec![
                "vehicle",
                "--speed",
                "20",
                "--power",
                "5000",
                "--approach",
                "seq-accel",
            ],
            vec!["unexpected argument '--approach'"],
        ),
        (
            vec!["traffic", "--out", "t.csv", "--approach", "co-opt"],
            vec!["unexpected argument '--approach'"],
        ),
    ]);
    let o = batchsim(&["vehicle", "--speed", "20", "--accel", "-1"]);
    assert!(o.status.success(), "{}", text(&o));
    let help = batchsim(&["reproduce", "--help"]);
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("Run only this approach (default: all three"),
        "{help}"
    );
}

#[test]
fn report_of_a_folder_that_is_not_a_sweep_exits_2() {
    let d = common::tmp("cli-limits", "report");
    let p = d.to_str().unwrap();
    refused(&[(vec!["report", p], vec!["not a sweep folder", "--plan"])]);
    assert!(!d.join("report.csv").exists(), "report.csv was written");
}

#[test]
fn figure_files_must_be_png_or_svg_before_anything_is_written() {
    let d = common::tmp("cli-limits", "figures");
    let trace = d.join("trace.csv");
    let (t, fig) = (trace.to_str().unwrap(), d.join("e"));
    let f = fig.to_str().unwrap();
    let png = d.join("t.jpg");
    refused(&[
        (
            vec!["episode", "--policy", "idm", "--out", t, "--plot", f],
            vec!["figure file", ".png or .svg"],
        ),
        (
            vec!["plot", d.to_str().unwrap(), "--out", png.to_str().unwrap()],
            vec!["figure file", "t.jpg"],
        ),
    ]);
    assert!(!trace.exists(), "the trace was written before the refusal");
}

#[test]
fn outputs_through_a_file_name_it_and_missing_folders_are_made() {
    let d = common::tmp("cli-limits", "paths");
    let file = d.join("afile");
    std::fs::write(&file, "x").unwrap();
    let under = |rest: &str| file.join(rest).to_str().unwrap().to_string();
    let (run, fig) = (under("run"), under("e.png"));
    let trace = d.join("trace.csv");
    refused(&[
        (
            vec!["train", "--steps", "100", "--out", &run],
            vec!["is a file", "afile"],
        ),
        (
            vec![
                "episode",
                "--policy",
                "idm",
                "--out",
                trace.to_str().unwrap(),
                "--plot",
                &fig,
            ],
            vec!["is a file", "afile"],
        ),
    ]);
    let deep = d.join("new/deeper/traffic.csv");
    let o = batchsim(&["traffic", "--seconds", "2", "--out", deep.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(deep.is_file());
    let deep = d.join("other/deeper/trace.csv");
    let o = batchsim(&[
        "episode",
        "--policy",
        "idm",
        "--out",
        deep.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(deep.is_file());
}

#[test]
fn outputs_never_replace_inputs_or_a_trained_run() {
    let d = common::tmp("cli-limits", "inputs");
    let arrivals = d.join("arrivals.csv");
    let text = "id,t_created,speed_factor\nmain.0,0.1,1.0\n";
    std::fs::write(&arrivals, text).unwrap();
    let a = arrivals.to_str().unwrap();
    // A run folder (its files need not be valid: the check comes first).
    let run = d.join("run");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("checkpoint.safetensors"), "x").unwrap();
    std::fs::write(run.join("best.safetensors"), "y").unwrap();
    let (r, best) = (run.to_str().unwrap(), run.join("best.safetensors"));
    let b = best.to_str().unwrap();
    refused(&[
        (
            vec!["traffic", "--arrivals", a, "--seconds", "1", "--out", a],
            vec!["--out", "reads"],
        ),
        (
            vec!["episode", "--checkpoint", r, "--out", b],
            vec!["--out", "reads"],
        ),
        (
            vec!["train", "--steps", "100", "--out", r],
            vec!["already holds a trained run", "--resume"],
        ),
    ]);
    assert_eq!(std::fs::read_to_string(&arrivals).unwrap(), text);
    assert_eq!(std::fs::read_to_string(&best).unwrap(), "y");
}
