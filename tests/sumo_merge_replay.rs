//! Alignment with SUMO 1.28 around merging vehicles: replaying
//! `tests/data/sumo-sample-merge` (its arrivals, and its 26 merging vehicles
//! along their recorded states) must reproduce SUMO's insertion step of every
//! main-road vehicle and its position and speed at every step (docs/MODEL.md
//! §1–2; issue 32).

use batchsim::traffic::ego_replay::{read_egos, Frame};
use batchsim::traffic::replay::{read_arrivals, simulate_merging, Source};
use batchsim::Config;
use std::collections::HashMap;
use std::path::PathBuf;

mod common;

fn sample_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/sumo-sample-merge")
}

/// SUMO's main-road rows, (step, id) → (d, v), and each main-road vehicle's
/// first step.
type Rows = HashMap<(u64, String), (f64, f64)>;

fn read_sumo_main() -> (Rows, HashMap<String, u64>) {
    let (header, lines) = common::gz_csv(&sample_dir().join("merge_trajectories.csv.gz"));
    let col = |n: &str| header.iter().position(|c| c == n).unwrap();
    let (ct, ci, cd, cv, ce) = (col("t"), col("id"), col("d"), col("v"), col("ego"));
    let mut rows = HashMap::new();
    let mut first = HashMap::new();
    for line in &lines {
        let f: Vec<&str> = line.split(',').collect();
        if f[ce] == "1" {
            continue;
        }
        let k = (f[ct].parse::<f64>().unwrap() * 10.0).round() as u64;
        let id = f[ci].to_string();
        first.entry(id.clone()).or_insert(k);
        rows.insert((k, id), (f[cd].parse().unwrap(), f[cv].parse().unwrap()));
    }
    (rows, first)
}

#[test]
fn replay_matches_sumo_merge_sample() {
    let cfg = Config::default();
    let arrivals = read_arrivals(&sample_dir().join("merge_arrivals.csv")).unwrap();
    let egos = read_egos(
        &sample_dir().join("merge_trajectories.csv.gz"),
        Frame::of(&cfg),
    )
    .unwrap();
    // Every episode of the sample (and one still under way at its end),
    // from its insertion on.
    let episodes = std::fs::read_to_string(sample_dir().join("merge_episodes.csv")).unwrap();
    for row in episodes.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        let k = (f[1].parse::<f64>().unwrap() * 10.0).round() as u64;
        let e = egos.iter().find(|e| e.name == f[0]).expect(f[0]);
        assert_eq!((e.first, e.d[0]), (k, -100.0), "{row}");
    }
    assert_eq!(egos.len(), episodes.lines().count());
    let (sumo, sumo_first) = read_sumo_main();
    let mut ours = HashMap::new();
    let mut ego_rows = 0;
    let sim = simulate_merging(&cfg, Source::Replay(&arrivals), &egos, 240.0, |s| {
        if s.ego {
            ego_rows += 1;
            return;
        }
        let key = (
            (s.t * 10.0).round() as u64,
            arrivals[s.id as usize].name.clone(),
        );
        ours.insert(key, (s.d, s.v));
    });
    // The merging vehicles' own rows are their records, every one.
    let recorded: usize = egos.iter().map(|e| e.d.len()).sum();
    assert_eq!(ego_rows, recorded);
    // Insertion steps: every main-road vehicle, exactly.
    assert_eq!(sim.inserted_at.len(), sumo_first.len(), "inserted vehicles");
    for (i, k) in sim.inserted_at.iter().enumerate() {
        let name = &arrivals[i].name;
        assert_eq!(Some(k), sumo_first.get(name), "insertion step of {name}");
    }
    // Every main-road vehicle at every step (the errors over the rows both
    // have first, so that a failure says how far off the replay is).
    let (mut max_dd, mut max_dv) = (0f64, 0f64);
    let mut worst = None;
    for (key, &(sd, sv)) in &sumo {
        if let Some(&(d, v)) = ours.get(key) {
            if (v - sv).abs() > max_dv {
                worst = Some(key.clone());
            }
            max_dd = max_dd.max((d - sd).abs());
            max_dv = max_dv.max((v - sv).abs());
        }
    }
    eprintln!("max |Δd| = {max_dd:e} m, max |Δv| = {max_dv:e} m/s (worst speed at {worst:?})");
    let missing: Vec<_> = sumo
        .keys()
        .filter(|k| !ours.contains_key(*k))
        .take(5)
        .collect();
    assert!(missing.is_empty(), "rows missing, e.g. {missing:?}");
    assert_eq!(ours.len(), sumo.len(), "row count");
    assert!(max_dd < 1e-6, "positions differ by up to {max_dd} m");
    assert!(
        max_dv < 1e-6,
        "speeds differ by up to {max_dv} m/s at {worst:?}"
    );
}

/// `batchsim traffic --arrivals … --ego … --out …` runs and marks the merging
/// vehicles' rows (`ego` = 1, their recorded positions), the main-road rows
/// `ego` = 0; without `--ego` the columns are today's.
#[test]
fn traffic_command_replays_merging_vehicles() {
    let dir = common::tmp("merge-replay", "cli");
    let out_csv = dir.join("out.csv");
    let run = |ego: bool| {
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_batchsim"));
        cmd.args(["traffic", "--seconds", "70", "--arrivals"])
            .arg(sample_dir().join("merge_arrivals.csv"))
            .arg("--out")
            .arg(&out_csv);
        if ego {
            cmd.arg("--ego")
                .arg(sample_dir().join("merge_trajectories.csv.gz"));
        }
        let out = cmd.output().expect("run batchsim");
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "{err}");
        std::fs::read_to_string(&out_csv).unwrap()
    };
    let text = run(true);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        header,
        "t,id,d,v,a,speed_factor,v_des,leader,leader_gap,ego"
            .split(',')
            .collect::<Vec<_>>()
    );
    let (mut egos, mut mains) = (0, 0);
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        match f[9] {
            "1" => {
                assert!(f[1].starts_with("ego."), "{line}");
                egos += 1;
                // ego.1 starts on the ramp at d = −100 m at t = 60 s.
                if f[0] == "60" {
                    assert_eq!((f[1], f[2]), ("ego.1", "-100"), "{line}");
                }
            }
            "0" => {
                assert!(f[1].starts_with("main."), "{line}");
                mains += 1;
            }
            x => panic!("ego column {x:?}: {line}"),
        }
    }
    // ego.1 from 60.0 to 68.4 s and ego.2 from 68.5 s: 85 + 15 rows by 69.9 s.
    assert_eq!(egos, 100, "merging-vehicle rows");
    assert!(mains > 5000, "{mains}");
    let plain = run(false);
    assert!(plain.starts_with("t,id,d,v,a,speed_factor,v_des,leader,leader_gap\n"));
    assert!(!plain.contains("ego."));
}
