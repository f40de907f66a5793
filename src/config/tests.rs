//! Tests of config assembly: the shipped files, overrides, typos, ranges,
//! removed keys and missing files.

use super::*;

#[test]
fn default_toml_is_default_and_paper_toml_differs_only_in_the_near_miss_term() {
    let def = Config::default();
    let cfg = Config::from_toml_str(DEFAULT_TOML, "default.toml").unwrap();
    // NaN != NaN: compare the serialised forms.
    assert_eq!(cfg.to_toml(), def.to_toml());
    let paper = Config::from_toml_str(PAPER_TOML, "paper.toml").unwrap();
    assert_eq!(paper.reward.w_gap, 0.0);
    assert!(def.reward.w_gap > 0.0);
    let mut def0 = def.clone();
    def0.reward.w_gap = 0.0;
    assert_eq!(paper.to_toml(), def0.to_toml());
    // And the shipped files hold every key (nothing left to defaults).
    let full: toml::Table = def.to_toml().parse().unwrap();
    for (name, text) in [("default.toml", DEFAULT_TOML), ("paper.toml", PAPER_TOML)] {
        let table: toml::Table = text.parse().unwrap();
        for (sec, v) in &full {
            let file_sec = table[sec].as_table().unwrap();
            for key in v.as_table().unwrap().keys() {
                assert!(file_sec.contains_key(key), "{name} lacks {sec}.{key}");
            }
        }
    }
}

/// Lifting the power limits is defined for seq-accel only.
#[test]
fn limits_off_only_under_seq_accel() {
    let sets = |a: &str| {
        vec![
            "phev.limits=false".to_string(),
            format!("run.approach=\"{a}\""),
        ]
    };
    assert!(!Config::load(None, &sets("seq-accel")).unwrap().phev.limits);
    for a in ["co-opt", "seq-power"] {
        let e = Config::load(None, &sets(a)).unwrap_err().to_string();
        assert!(e.contains("phev.limits") && e.contains(a), "{e}");
    }
}

#[test]
fn typo_names_key_and_alternatives() {
    let err = Config::from_toml_str("[phev]\nmasss = 3.0\n", "t").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("masss") && msg.contains("mass"), "{msg}");
}

#[test]
fn out_of_range_names_field_value_and_range() {
    let err = Config::load(None, &["phev.mass=-3".into()]).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("phev.mass") && msg.contains("-3") && msg.contains("> 0"),
        "{msg}"
    );
    let err = Config::load(None, &["phev.p_b_min=40000".into()]).unwrap_err();
    assert!(err.to_string().contains("phev.p_b_min"), "{err}");
    // The time step is checked first, by name (other limits depend on it).
    for dt in ["0", "nan", "-0.1", "1e5", "0.0001"] {
        let err = Config::load(None, &[format!("run.dt={dt}")]).unwrap_err();
        assert!(
            err.to_string().starts_with("invalid value for `run.dt`"),
            "{dt}: {err}"
        );
    }
    let err = Config::load(None, &["geometry.main_start=0".into()]).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("invalid value for `geometry.main_start`"),
        "{msg}"
    );
    let err = Config::load(None, &["run.init_soc_max=1.5".into()]).unwrap_err();
    assert!(err.to_string().contains("run.init_soc_max"), "{err}");
}

#[test]
fn set_overrides_and_approach_parse() {
    let cfg = Config::load(
        None,
        &["run.approach=seq-accel".into(), "reward.w_c=0.02".into()],
    )
    .unwrap();
    assert_eq!(cfg.run.approach, Approach::SeqAccel);
    assert_eq!(cfg.reward.w_c, 0.02);
    assert!(Approach::parse("co-optt")
        .unwrap_err()
        .to_string()
        .contains("seq-power"));
    let err = Config::load(None, &["nosuch.key=1".into()]).unwrap_err();
    assert!(err.to_string().contains("nosuch"), "{err}");
}

/// A table in memory is a config file's contents: the same config as
/// the file with the same text, overrides on top, and its errors name
/// the origin given.
#[test]
fn load_table_equals_load_of_the_same_file() {
    let text = "[reward]\nw_c = 0.02\n\n[run]\napproach = \"seq-power\"\n";
    let path = std::env::temp_dir().join(format!("bs-load-table-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let sets = ["reward.w_j=0.3".to_string()];
    let from_file = Config::load(Some(&path), &sets).unwrap();
    std::fs::remove_file(&path).unwrap();
    let table: toml::Table = text.parse().unwrap();
    let from_table = Config::load_table(table, "a dict", &sets).unwrap();
    assert_eq!(from_table.to_toml(), from_file.to_toml());
    assert_eq!(from_table.run.approach, Approach::SeqPower);
    assert_eq!((from_table.reward.w_c, from_table.reward.w_j), (0.02, 0.3));
    let bad: toml::Table = "[phev]\nmasss = 3.0\n".parse().unwrap();
    let msg = Config::load_table(bad, "a dict", &[])
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("a dict: ") && msg.contains("masss"),
        "{msg}"
    );
}

#[test]
fn a_removed_key_says_what_replaced_it() {
    let err = Config::from_toml_str("[geometry]\njunction_length = 15.0\n", "old.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("old.toml: `geometry.junction_length` no longer exists"),
        "{err}"
    );
    assert!(
        err.contains("junction_start") && err.contains("junction_end"),
        "{err}"
    );
    let err = Config::load(None, &["geometry.junction_length=15".into()])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("geometry.junction_length` no longer exists"),
        "{err}"
    );
}

#[test]
fn missing_file_names_path() {
    let err = Config::load(Some(Path::new("/no/such/cfg.toml")), &[]).unwrap_err();
    assert!(err.to_string().contains("/no/such/cfg.toml"), "{err}");
}

/// Durations are bounded in steps of run.dt, so that a mistyped one is
/// refused instead of running for days; the training budget is at least one
/// step.
#[test]
fn durations_and_budget_have_upper_and_lower_bounds() {
    for key in ["traffic.warmup_s", "traffic.buffer_s", "run.episode_s"] {
        let at_max = format!("{key}={}", MAX_PHASE_STEPS * 0.1);
        Config::load(None, &[at_max]).unwrap();
        let err = Config::load(None, &[format!("{key}=1e15")]).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains(key) && msg.contains("steps of run.dt"),
            "{msg}"
        );
        // The bound scales with the time step.
        let sets = [format!("{key}=2e5"), "run.dt=0.2".into()];
        Config::load(None, &sets).unwrap();
    }
    let err = Config::load(None, &["run.steps=0".into()]).unwrap_err();
    assert!(err.to_string().contains("run.steps"), "{err}");
}

/// A section given as an array is refused (serde would fill its fields in
/// order), and a wrong type brought in by an override names the overrides,
/// not the file.
#[test]
fn sections_are_tables_and_override_errors_name_the_overrides() {
    let err = Config::from_toml_str("reward = [1.0, 2.0]\n", "f.toml").unwrap_err();
    let msg = err.to_string();
    assert!(msg.starts_with("f.toml: `reward` must be a table"), "{msg}");
    let table: toml::Table = "[reward]\nw_gap = 0.5\n".parse().unwrap();
    let err = Config::load_table(table.clone(), "f.toml", &["reward.w_m=\"x\"".into()]);
    let msg = err.unwrap_err().to_string();
    assert!(
        msg.starts_with("the overrides (--set)") && msg.contains("reward.w_m"),
        "{msg}"
    );
    let bad: toml::Table = "[reward]\nw_gap = \"y\"\n".parse().unwrap();
    let err = Config::load_table(bad, "f.toml", &["reward.w_m=1".into()]).unwrap_err();
    assert!(err.to_string().starts_with("f.toml:"), "{err}");
}

/// `first_difference` names the first differing key with both values, and
/// NaN settings (an unset target entropy) compare equal.
#[test]
fn first_difference_names_the_key_and_both_values() {
    let a = Config::default();
    assert!(a.sac.target_entropy.is_nan());
    assert_eq!(a.first_difference(&a.clone()), None);
    let mut b = a.clone();
    b.phev.mass = 1700.0;
    b.run.seed = 3;
    let (key, was, now) = a.first_difference(&b).unwrap();
    assert_eq!((key.as_str(), now.as_str()), ("phev.mass", "1700.0"));
    assert_eq!(was, format!("{:?}", a.phev.mass));
}

/// Variations that would make the model silently inconsistent are refused,
/// each by the key the user set and why; nearby consistent ones load.
#[test]
fn inconsistent_variations_name_their_key_and_reason() {
    let refused = |sets: &[&str], key: &str, why: &str| {
        let s: Vec<String> = sets.iter().map(|x| x.to_string()).collect();
        let msg = Config::load(None, &s).unwrap_err().to_string();
        assert!(
            msg.starts_with(&format!("invalid value for `{key}`")) && msg.contains(why),
            "{sets:?}: {msg}"
        );
    };
    // SUMO iterates its IDM twice from a step of 0.375 s on.
    refused(&["run.dt=0.375"], "run.dt", "internal iteration");
    refused(&["run.dt=1"], "run.dt", "internal iteration");
    // Durations are whole numbers of steps (they used to be rounded).
    refused(
        &["run.episode_s=0.04"],
        "run.episode_s",
        "whole number of steps",
    );
    refused(
        &["run.dt=0.3", "traffic.warmup_s=60"],
        "traffic.buffer_s",
        "e.g. 9.9 or 10.2 s",
    );
    // Success with the vehicle's back still on the junction.
    refused(
        &["geometry.success_d=0"],
        "geometry.success_d",
        "junction_end",
    );
    // A constant speed factor outside its own bounds.
    refused(
        &[
            "traffic.speed_factor_std=0",
            "traffic.speed_factor_mean=1.2",
        ],
        "traffic.speed_factor_mean",
        "speed_factor_std = 0",
    );
    // The insertion and removal points name the keys that bound them.
    refused(
        &["geometry.main_start=-400"],
        "traffic.insert_d",
        "does not move with them",
    );
    refused(
        &["geometry.main_end=200"],
        "traffic.remove_d",
        "geometry.main_end",
    );
    // A sensing circle that misses the main road at the start.
    refused(
        &["geometry.sensing_radius=20"],
        "geometry.sensing_radius",
        "28.742",
    );
    refused(
        &["geometry.ramp_angle_deg=90", "geometry.sensing_radius=100"],
        "geometry.sensing_radius",
        "100.000 m off the main road",
    );
    for ok in [
        &["run.dt=0.05"][..],
        &["run.dt=0.25"],
        &[
            "run.dt=0.3",
            "traffic.buffer_s=9.9",
            "traffic.warmup_s=60",
            "run.episode_s=30",
        ],
        &["geometry.success_d=6.71"],
        &["traffic.speed_factor_std=0"],
        &["geometry.sensing_radius=28.75"],
    ] {
        let s: Vec<String> = ok.iter().map(|x| x.to_string()).collect();
        Config::load(None, &s).unwrap_or_else(|e| panic!("{ok:?}: {e}"));
    }
}
