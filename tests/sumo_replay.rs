//! Alignment with SUMO 1.28: replaying `tests/data/sumo-sample/arrivals.csv`
//! must reproduce SUMO's insertion steps for every vehicle and its positions
//! and speeds (docs/MODEL.md §2; issue 3).

use batchsim::traffic::replay::{read_arrivals, simulate, Source};
use batchsim::Config;
use std::collections::HashMap;
use std::path::PathBuf;

mod common;

fn sample_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sumo-sample")
}

struct SumoRow {
    d: f64,
    v: f64,
    a: f64,
}

fn read_sumo() -> (HashMap<(u64, String), SumoRow>, HashMap<String, u64>) {
    let (header, lines) = common::gz_csv(&sample_dir().join("trajectories.csv.gz"));
    let col = |n: &str| header.iter().position(|c| c == n).unwrap();
    let (ct, ci, cd, cv, ca) = (col("t"), col("id"), col("d"), col("v"), col("a"));
    let mut rows = HashMap::new();
    let mut first = HashMap::new();
    for line in &lines {
        let f: Vec<&str> = line.split(',').collect();
        let k = (f[ct].parse::<f64>().unwrap() * 10.0).round() as u64;
        let id = f[ci].to_string();
        first.entry(id.clone()).or_insert(k);
        rows.insert(
            (k, id),
            SumoRow {
                d: f[cd].parse().unwrap(),
                v: f[cv].parse().unwrap(),
                a: f[ca].parse().unwrap(),
            },
        );
    }
    (rows, first)
}

#[test]
fn replay_matches_sumo_sample() {
    let arrivals = read_arrivals(&sample_dir().join("arrivals.csv")).unwrap();
    let (sumo, sumo_first) = read_sumo();
    let cfg = Config::default();
    let mut ours = HashMap::new();
    let sim = simulate(&cfg, Source::Replay(&arrivals), 120.0, |s| {
        ours.insert(
            (
                (s.t * 10.0).round() as u64,
                arrivals[s.id as usize].name.clone(),
            ),
            (s.d, s.v, s.a),
        );
    });
    // Insertion steps: every vehicle, exactly.
    assert_eq!(
        sim.inserted_at.len(),
        sumo_first.len(),
        "number of inserted vehicles"
    );
    for (i, k) in sim.inserted_at.iter().enumerate() {
        let name = &arrivals[i].name;
        assert_eq!(Some(k), sumo_first.get(name), "insertion step of {name}");
    }
    // Same set of (t, id) rows and the same states.
    assert_eq!(ours.len(), sumo.len(), "row count");
    let (mut max_dd, mut max_dv, mut max_da) = (0f64, 0f64, 0f64);
    for (key, s) in &sumo {
        let &(d, v, a) = ours
            .get(key)
            .unwrap_or_else(|| panic!("missing row {key:?}"));
        max_dd = max_dd.max((d - s.d).abs());
        max_dv = max_dv.max((v - s.v).abs());
        max_da = max_da.max((a - s.a).abs());
    }
    eprintln!("max |Δd| = {max_dd:e} m, max |Δv| = {max_dv:e} m/s, max |Δa| = {max_da:e} m/s²");
    assert!(max_dd < 1e-9, "positions differ by up to {max_dd} m");
    assert!(max_dv < 1e-9, "speeds differ by up to {max_dv} m/s");
    assert!(max_da < 1e-8, "accelerations differ by up to {max_da} m/s²");
}

/// `batchsim traffic` with bad input: exit code 2 and a message naming the
/// file (and, for a malformed file, the line and the missing column), each
/// reason said once.
#[test]
fn traffic_command_names_bad_files() {
    let dir = common::tmp("replay", "bad-files");
    let missing = dir.join("no-such-arrivals.csv");
    let malformed = dir.join("malformed.csv");
    std::fs::write(&malformed, "id,t_created\n1,0.5\n").unwrap();
    let out_csv = dir.join("out.csv");
    let run = |arrivals: &std::path::Path| {
        std::process::Command::new(env!("CARGO_BIN_EXE_batchsim"))
            .args(["traffic", "--seconds", "1", "--arrivals"])
            .arg(arrivals)
            .arg("--out")
            .arg(&out_csv)
            .output()
            .expect("run batchsim")
    };
    let out = run(&missing);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&*missing.to_string_lossy()), "{err}");
    // The operating system's own words for it, said once.
    let reason = std::fs::File::open(&missing).unwrap_err().to_string();
    assert_eq!(err.matches(&*reason).count(), 1, "{reason:?} once: {err}");
    let out = run(&malformed);
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{err}");
    for needle in [&*malformed.to_string_lossy(), "line 1", "speed_factor"] {
        assert!(err.contains(needle), "{needle}: {err}");
    }
    assert!(!out_csv.exists(), "no output for bad input");
}
