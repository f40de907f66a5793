//! Integration tests of the PHEV model (docs/MODEL.md §3–§4): hand-computed reference
//! cases, an independent textbook re-implementation of the paper's equations,
//! property tests over random speeds / SOCs / actions for all three approaches,
//! and smoke tests of `batchsim vehicle`.

use batchsim::config::{Approach, Phev};
use batchsim::vehicle::{Demand, PowerStep, Powertrain};
use proptest::prelude::*;
use std::process::Command;

fn pt() -> Powertrain {
    Powertrain::new(&Phev::default(), 0.1).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

// ---------------------------------------------------------------- hand values

#[test]
fn cruise_at_29_needs_13_07_kw() {
    // F_res = 0.5·1.2·0.25·2.6·29² + (5.32e-3 + 4.81e-5·29)·1587.6·9.81 = 432.570 N;
    // P_d = 432.570·29/0.96 = 13 067.2 W.
    let p = pt().inverse_power(29.0, 0.0);
    assert!(close(p, 13_067.2, 0.5), "{p}");
}

#[test]
fn full_power_at_25_gives_2_19() {
    // P_d = 73 000 + 26 730 = 99 730 W; a = (99 730·0.96/25 − 345.330)/1587.6 = 2.1947 m/s².
    let pt = pt();
    let (_, hi) = pt.p_d_range();
    assert!(close(hi, 99_730.0, 1e-9));
    let a = pt.accel(25.0, pt.params().p_eng_max + pt.p_mg_max());
    assert!(close(a, 2.1947, 1e-4), "{a}");
}

#[test]
fn c_max_is_5_59e_4() {
    // (0.93·6.315e-8·73 000 + 0.13/3.6e6·30 000/(0.97·0.86))·0.1 = 5.58590e-4 USD.
    let c = pt().c_max();
    assert!(close(c, 5.5859e-4, 1e-8), "{c}");
}

#[test]
fn regeneration_before_friction() {
    let pt = pt();
    let small = pt.step_demand(
        Demand::Split {
            p_eng: 0.0,
            p_cb: -5_000.0,
        },
        20.0,
        0.5,
    );
    assert_eq!(small.split.p_mg, -5_000.0);
    assert_eq!(small.split.p_fbk, 0.0);
    // −80 kW: generator at max(−42 000, −30 300/0.9) = −33 666.67 W, friction −46 333.33 W.
    let large = pt.step_demand(
        Demand::Split {
            p_eng: 0.0,
            p_cb: -80_000.0,
        },
        20.0,
        0.5,
    );
    assert!(close(large.split.p_mg, -33_666.666_7, 1e-3));
    assert!(close(large.split.p_fbk, -46_333.333_3, 1e-3));
    assert!(close(large.split.p_b, -30_000.0, 1e-6));
    assert!(large.cost_elec < 0.0 && large.soc_rate > 0.0);
}

#[test]
fn blended_cd_engine_off_while_battery_suffices() {
    let pt = pt();
    // Battery alone supplies up to P_mg,max = 26 730 W (P_b = 30 kW).
    for p in [-90_000.0, -1.0, 0.0, 5_000.0, 26_730.0] {
        let s = pt.step_demand(Demand::Power(p), 22.0, 0.4);
        assert_eq!(s.split.p_eng, 0.0, "P_d {p}");
        assert_eq!(s.fuel_rate, 0.0);
    }
    let s = pt.step_demand(Demand::Power(26_731.0), 22.0, 0.4);
    assert_eq!((s.split.p_eng, s.split.p_mg), (26_731.0, 0.0));
}

#[test]
fn seq_accel_2_6_at_25_saturates() {
    // (1587.6·2.6 + 345.33)·25/0.96 = 116 487 W > 99 730 W.
    let pt = pt();
    assert!(close(pt.inverse_power(25.0, 2.6), 116_486.8, 0.5));
    let s = pt.step(Approach::SeqAccel, &[1.0], 25.0, 0.6);
    assert!(s.saturated);
    assert!(s.accel < 2.6 && close(s.accel, 2.1947, 1e-4));
    assert!(!pt.step(Approach::SeqAccel, &[-0.5], 25.0, 0.6).saturated);
}

// ------------------------------------------------- independent textbook model

/// The paper's equations written out directly from the raw parameters, with no
/// derived constants, for the seq-power path (blended CD of a demand in range).
fn textbook_power_step(p: &Phev, p_d: f64, v: f64, soc: f64) -> (f64, f64, f64, f64, f64) {
    let p_mg_max = p.p_m_max.min((p.p_b_max - p.p_aux) * p.eta_m);
    let p_mg_min = p.p_g_min.max((p.p_b_min - p.p_aux) / p.eta_g);
    let (p_eng, p_mg) = if p_d <= p_mg_max {
        (0.0, p_d.max(p_mg_min))
    } else {
        let e = p_d.min(p.p_eng_max);
        (e, p_d - e)
    };
    let p_b = if p_mg >= 0.0 {
        p_mg / p.eta_m + p.p_aux
    } else {
        p_mg * p.eta_g + p.p_aux
    };
    let voc = p.b1 * soc * soc + p.b2 * soc + p.b3;
    let rb = p.c1 * soc * soc + p.c2 * soc + p.c3;
    let soc_rate = -(voc - (voc * voc - 4.0 * rb * p_b).sqrt()) / (2.0 * rb * p.q_max);
    let fuel = if p_eng > 0.0 {
        p.a1 * p_eng + p.a2
    } else {
        0.0
    };
    let cost = (p.k_f * fuel + p.k_e / 3.6e6 * p_b / (p.eta_b * p.eta_chr)) * 0.1;
    let eta = if p_d >= 0.0 { p.eta_t } else { 1.0 / p.eta_t };
    let f_res = 0.5 * p.rho * p.c_d * p.area * v * v + (p.mu + p.mu2 * v) * p.mass * p.g;
    let a = (p_d * eta / v.max(p.v_floor) - f_res) / p.mass;
    (p_eng, p_b, soc_rate, cost, a)
}

// ---------------------------------------------------------------- properties

fn check_limits(pt: &Powertrain, s: &PowerStep) -> Result<(), TestCaseError> {
    let p = pt.params();
    let sp = &s.split;
    let tol = 1e-6;
    let all = [
        sp.p_d,
        sp.p_eng,
        sp.p_mg,
        sp.p_fbk,
        sp.p_b,
        s.accel,
        s.fuel_rate,
        s.soc_rate,
        s.soc_new,
        s.cost_fuel,
        s.cost_elec,
    ];
    prop_assert!(all.iter().all(|x| x.is_finite()), "{s:?}");
    prop_assert!(
        (sp.p_d - (sp.p_eng + sp.p_mg + sp.p_fbk)).abs() <= 1e-9,
        "balance {sp:?}"
    );
    prop_assert!(sp.p_eng >= 0.0 && sp.p_eng <= p.p_eng_max, "engine {sp:?}");
    prop_assert!(
        sp.p_mg >= pt.p_mg_min() - tol && sp.p_mg <= pt.p_mg_max() + tol,
        "mg {sp:?}"
    );
    prop_assert!(
        sp.p_mg >= p.p_g_min && sp.p_mg <= p.p_m_max,
        "own mg {sp:?}"
    );
    prop_assert!(
        sp.p_fbk >= p.p_brk_min - tol && sp.p_fbk <= 0.0,
        "brake {sp:?}"
    );
    prop_assert!(
        sp.p_b >= p.p_b_min - tol && sp.p_b <= p.p_b_max + tol,
        "battery {sp:?}"
    );
    prop_assert!((0.0..=1.0).contains(&s.soc_new));
    if sp.p_b > 0.0 {
        prop_assert!(s.soc_rate < 0.0 && s.cost_elec > 0.0, "{s:?}");
    } else if sp.p_b < 0.0 {
        prop_assert!(s.soc_rate > 0.0 && s.cost_elec < 0.0, "{s:?}");
    }
    prop_assert!(s.fuel_rate >= 0.0 && (s.fuel_rate > 0.0) == (sp.p_eng > 0.0));
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn every_approach_respects_balance_and_limits(
        v in 0.0f64..40.0,
        soc in 0.0f64..=1.0,
        x0 in -1.0f32..=1.0,
        x1 in -1.0f32..=1.0,
    ) {
        let pt = pt();
        for ap in Approach::ALL {
            let s = pt.step(ap, &[x0, x1], v, soc);
            check_limits(&pt, &s)?;
            prop_assert!((s.accel - pt.accel(v, s.split.p_d)).abs() < 1e-12);
            if s.split.p_b > 0.0 {
                prop_assert!(s.soc_new < soc || soc == 0.0);
            } else if s.split.p_b < 0.0 {
                prop_assert!(s.soc_new > soc || soc == 1.0);
            }
            match ap {
                Approach::SeqAccel => prop_assert!(s.accel_demand.is_finite()),
                _ => prop_assert!(s.accel_demand.is_nan() && !s.saturated),
            }
        }
    }

    #[test]
    fn out_of_range_and_nan_actions_are_clipped(
        v in 0.0f64..40.0,
        soc in 0.0f64..=1.0,
        x0 in prop_oneof![Just(f32::NAN), -1e6f32..1e6],
        x1 in prop_oneof![Just(f32::NAN), -1e6f32..1e6],
    ) {
        let pt = pt();
        for ap in Approach::ALL {
            check_limits(&pt, &pt.step(ap, &[x0, x1], v, soc))?;
        }
    }

    #[test]
    fn seq_power_matches_textbook_equations(
        v in 0.0f64..40.0,
        soc in 0.0f64..=1.0,
        x in -1.0f32..=1.0,
    ) {
        let pt = pt();
        let s = pt.step(Approach::SeqPower, &[x], v, soc);
        let (p_eng, p_b, soc_rate, cost, a) = textbook_power_step(pt.params(), s.split.p_d, v, soc);
        prop_assert!((s.split.p_eng - p_eng).abs() < 1e-6);
        prop_assert!((s.split.p_b - p_b).abs() < 1e-6);
        prop_assert!((s.soc_rate - soc_rate).abs() <= 1e-9 * soc_rate.abs() + 1e-15);
        prop_assert!((s.cost() - cost).abs() < 1e-12);
        prop_assert!((s.accel - a).abs() < 1e-9);
        let (lo, hi) = pt.p_d_range();
        let want_p_d = lo + (f64::from(x) + 1.0) * 0.5 * (hi - lo);
        prop_assert!((s.split.p_d - want_p_d).abs() < 1e-6);
    }

    #[test]
    fn blended_cd_engine_on_only_when_needed(p_d in -200_000.0f64..110_000.0) {
        let pt = pt();
        let s = pt.split_blended_cd(p_d);
        if p_d <= pt.p_mg_max() {
            prop_assert_eq!(s.p_eng, 0.0);
        } else {
            prop_assert!(s.p_eng > 0.0);
        }
        if p_d < 0.0 && p_d >= pt.p_mg_min() {
            prop_assert_eq!(s.p_fbk, 0.0);
        }
        if p_d < pt.p_mg_min() {
            prop_assert_eq!(s.p_mg, pt.p_mg_min());
        }
    }

    #[test]
    fn action_for_accel_round_trips(v in 0.0f64..40.0, a in -4.5f64..2.6, soc in 0.0f64..=1.0) {
        let pt = pt();
        let (lo, hi) = pt.p_d_range();
        let p_d = pt.inverse_power(v, a);
        prop_assume!(p_d >= lo && p_d <= hi);
        for ap in Approach::ALL {
            let mut act = [0.0f32; 2];
            pt.action_for_accel(ap, v, a, &mut act);
            prop_assert!(act.iter().all(|x| (-1.0..=1.0).contains(x)));
            let s = pt.step(ap, &act, v, soc);
            prop_assert!(!s.saturated, "{ap}: {s:?}");
            prop_assert!((s.accel - a).abs() < 1e-4, "{ap}: a {a} got {}", s.accel);
        }
    }
}

// ------------------------------------------------------------------- binary

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_batchsim"))
        .arg("vehicle")
        .args(args)
        .output()
        .expect("run batchsim")
}

fn json(args: &[&str]) -> serde_json::Value {
    let out = run(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON object")
}

fn assert_json_matches(j: &serde_json::Value, s: &PowerStep) {
    let get = |k: &str| j[k].as_f64().unwrap_or_else(|| panic!("key {k} in {j}"));
    for (k, want) in [
        ("p_d_w", s.split.p_d),
        ("p_eng_w", s.split.p_eng),
        ("p_mg_w", s.split.p_mg),
        ("p_fbk_w", s.split.p_fbk),
        ("p_b_w", s.split.p_b),
        ("fuel_rate_kg_s", s.fuel_rate),
        ("soc_rate_per_s", s.soc_rate),
        ("cost_usd_per_step", s.cost_fuel + s.cost_elec),
        ("cost_fuel_usd_per_step", s.cost_fuel),
        ("cost_electricity_usd_per_step", s.cost_elec),
        ("accel_mps2", s.accel),
    ] {
        let got = get(k);
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1.0),
            "{k}: {got} vs {want}"
        );
    }
    assert_eq!(j["saturated"].as_bool(), Some(s.saturated));
}

#[test]
fn binary_json_agrees_with_library() {
    let pt = pt();
    let j = json(&["--speed", "25", "--accel", "2.6", "--soc", "0.7", "--json"]);
    assert_json_matches(&j, &pt.step_demand(Demand::Accel(2.6), 25.0, 0.7));
    assert_eq!(j["saturated"], true);
    let j = json(&["--speed", "18", "--power", "-60000", "--json"]);
    assert_json_matches(&j, &pt.step_demand(Demand::Power(-60_000.0), 18.0, 0.6));
    let j = json(&[
        "--speed",
        "30",
        "--engine",
        "20000",
        "--combined",
        "-45000",
        "--json",
    ]);
    let s = pt.step_demand(
        Demand::Split {
            p_eng: 20_000.0,
            p_cb: -45_000.0,
        },
        30.0,
        0.6,
    );
    assert_json_matches(&j, &s);
    assert!(j["p_fbk_w"].as_f64().unwrap() < 0.0);
}

#[test]
fn binary_table_by_default() {
    let out = run(&["--speed", "29", "--accel", "0"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("P_d") && text.contains("13067.2 W"), "{text}");
}

#[test]
fn binary_rejects_bad_input_with_exit_2() {
    for (args, needle) in [
        (vec!["--speed", "-3", "--power", "1000"], "--speed"),
        (vec!["--speed", "NaN", "--power", "1000"], "--speed"),
        (vec!["--speed", "1e9", "--accel", "0"], "--speed"),
        (
            vec!["--speed", "10", "--soc", "1.5", "--power", "0"],
            "--soc",
        ),
        (
            vec!["--speed", "10", "--engine", "80000", "--combined", "0"],
            "--engine",
        ),
        (
            vec!["--speed", "10", "--engine", "0", "--combined", "-1e6"],
            "--combined",
        ),
        (vec!["--speed", "10", "--power", "2e5"], "--power"),
        (vec!["--speed", "10"], "--accel"),
    ] {
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        if needle != "--accel" {
            assert!(err.contains("allowed"), "{args:?}: {err}");
        }
    }
}

/// Every option that takes a negative value accepts it in any float syntax
/// (`-3e-05`, `-1.5E+4`, `-.5`): clap's own negative-number check rejected
/// exponents ("unexpected argument '-3' found"). Each is checked against
/// the library at that value, or, where the value is out of range, for the
/// range error that names the option (not clap's parse error).
#[test]
fn negative_values_in_any_float_syntax() {
    let pt = pt();
    let j = json(&["--speed", "24", "--accel", "-3e-05", "--json"]);
    assert_json_matches(&j, &pt.step_demand(Demand::Accel(-3e-5), 24.0, 0.6));
    let j = json(&["--speed", "24", "--power", "-1.5E+4", "--json"]);
    assert_json_matches(&j, &pt.step_demand(Demand::Power(-1.5e4), 24.0, 0.6));
    let j = json(&[
        "--speed",
        "24",
        "--engine",
        "-0.0",
        "--combined",
        "-2.5e4",
        "--json",
    ]);
    let split = Demand::Split {
        p_eng: 0.0,
        p_cb: -2.5e4,
    };
    assert_json_matches(&j, &pt.step_demand(split, 24.0, 0.6));
    for (args, needle) in [
        (vec!["--speed", "-1e0", "--accel", "0"], "--speed"),
        (
            vec!["--speed", "24", "--soc", "-.5", "--accel", "0"],
            "--soc",
        ),
        (
            vec!["--speed", "24", "--engine", "-1e3", "--combined", "0"],
            "--engine",
        ),
    ] {
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.contains("allowed"),
            "{args:?}: {err}"
        );
    }
}
