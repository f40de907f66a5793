//! `batchsim vehicle`: what the PHEV powertrain (docs/MODEL.md §3–§4) does for one
//! demand at one speed and SOC.
//!
//! `--accel A` goes through inverse dynamics + blended CD (as seq-accel; may
//! saturate), `--power P` through blended CD (as seq-power), `--engine W
//! --combined W` through the co-opt split. Prints a table, or one JSON object
//! with `--json`. Out-of-range input is an error naming the flag, its value and
//! the allowed range (exit code 2).

use crate::cli::VehicleArgs;
use anyhow::Result;
use batchsim::error::Error;
use batchsim::vehicle::{Demand, PowerStep, Powertrain};
use std::process::ExitCode;

pub fn run(args: VehicleArgs) -> Result<ExitCode> {
    let cfg = args.common.load()?;
    let pt = Powertrain::from_config(&cfg)?;
    let demand = parse_demand(&pt, &args)?;
    let step = pt.step_demand(demand, args.speed, args.soc);
    if args.json {
        super::print_json(&to_json(&pt, &args, &step));
    } else {
        print_table(&pt, &args, &step);
    }
    Ok(ExitCode::SUCCESS)
}

/// Check every flag and turn them into one [`Demand`].
fn parse_demand(pt: &Powertrain, a: &VehicleArgs) -> Result<Demand, Error> {
    // 100 m/s (360 km/h) is far beyond the car's top speed; the model is
    // not meant above it.
    check("--speed", a.speed, 0.0, 100.0, "m/s")?;
    check("--soc", a.soc, 0.0, 1.0, "")?;
    if let Some(acc) = a.accel {
        check("--accel", acc, f64::NEG_INFINITY, f64::INFINITY, "m/s²")?;
        return Ok(Demand::Accel(acc));
    }
    if let Some(p) = a.power {
        let (lo, hi) = pt.p_d_range();
        check("--power", p, lo, hi, "W")?;
        return Ok(Demand::Power(p));
    }
    match (a.engine, a.combined) {
        (Some(p_eng), Some(p_cb)) => {
            let (lo, hi) = pt.p_eng_range();
            check("--engine", p_eng, lo, hi, "W")?;
            let (lo, hi) = pt.p_cb_range();
            check("--combined", p_cb, lo, hi, "W")?;
            Ok(Demand::Split { p_eng, p_cb })
        }
        _ => Err(Error::Input(
            "a demand is required: --accel A, --power P, or --engine W with --combined W"
                .to_string(),
        )),
    }
}

/// `value` must be finite and in [lo, hi] (an infinite bound means unbounded).
fn check(flag: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), Error> {
    if value.is_finite() && value >= lo && value <= hi {
        return Ok(());
    }
    let bound = |x: f64| {
        if x == f64::INFINITY {
            "∞".to_string()
        } else if x == f64::NEG_INFINITY {
            "−∞".to_string()
        } else {
            format!("{x}")
        }
    };
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(Error::invalid(
        flag,
        value,
        format!(
            "finite, in {}{}, {}{}{unit}",
            if lo.is_finite() { "[" } else { "(" },
            bound(lo),
            bound(hi),
            if hi.is_finite() { "]" } else { ")" },
        ),
    ))
}

fn to_json(pt: &Powertrain, a: &VehicleArgs, s: &PowerStep) -> serde_json::Value {
    let (p_d_min, p_d_max) = pt.p_d_range();
    let finite = |x: f64| x.is_finite().then_some(x);
    serde_json::json!({
        "speed_mps": a.speed,
        "soc": a.soc,
        "p_d_w": s.split.p_d,
        "p_eng_w": s.split.p_eng,
        "p_mg_w": s.split.p_mg,
        "p_fbk_w": s.split.p_fbk,
        "p_b_w": s.split.p_b,
        "fuel_rate_kg_s": s.fuel_rate,
        "soc_rate_per_s": s.soc_rate,
        "soc_new": s.soc_new,
        "cost_usd_per_step": s.cost(),
        "cost_fuel_usd_per_step": s.cost_fuel,
        "cost_electricity_usd_per_step": s.cost_elec,
        "accel_mps2": s.accel,
        "accel_demand_mps2": finite(s.accel_demand),
        "speed_next_mps": (a.speed + s.accel * pt.dt()).max(0.0),
        "saturated": s.saturated,
        "p_d_min_w": p_d_min,
        "p_d_max_w": p_d_max,
        "p_mg_min_w": pt.p_mg_min(),
        "p_mg_max_w": pt.p_mg_max(),
        "dt_s": pt.dt(),
    })
}

fn print_table(pt: &Powertrain, a: &VehicleArgs, s: &PowerStep) {
    let (p_d_min, p_d_max) = pt.p_d_range();
    let rows: [(&str, String); 16] = [
        ("speed", format!("{:.3} m/s", a.speed)),
        ("SOC", format!("{:.4}", a.soc)),
        (
            "accel demand",
            if s.accel_demand.is_nan() {
                "-".to_string()
            } else {
                format!("{:.4} m/s²", s.accel_demand)
            },
        ),
        ("P_d", format!("{:.1} W", s.split.p_d)),
        ("P_eng", format!("{:.1} W", s.split.p_eng)),
        ("P_mg", format!("{:.1} W", s.split.p_mg)),
        ("P_fbk", format!("{:.1} W", s.split.p_fbk)),
        ("P_b", format!("{:.1} W", s.split.p_b)),
        ("fuel rate", format!("{:.6e} kg/s", s.fuel_rate)),
        ("SOC rate", format!("{:.6e} 1/s", s.soc_rate)),
        ("cost (fuel)", format!("{:.6e} USD/step", s.cost_fuel)),
        (
            "cost (electricity)",
            format!("{:.6e} USD/step", s.cost_elec),
        ),
        ("cost", format!("{:.6e} USD/step", s.cost())),
        ("accel", format!("{:.4} m/s²", s.accel)),
        ("saturated", format!("{}", s.saturated)),
        (
            "P_d range",
            format!("[{p_d_min:.1}, {p_d_max:.1}] W (Δt = {} s)", pt.dt()),
        ),
    ];
    for (name, value) in rows {
        println!("{name:<20} {value}");
    }
}
