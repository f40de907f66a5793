//! The one validation of a config ([`Config::validate`]): every value
//! against its allowed range, with errors that name the field, the value and
//! what is allowed (docs/MODEL.md gives the meaning of each).

use super::{Approach, Config};
use crate::error::{Error, Result};

impl Config {
    /// Check every value once; errors name field, value and allowed range.
    pub fn validate(&self) -> Result<()> {
        // The time step first: other limits are given in steps of it.
        let u = &self.run;
        if !(u.dt >= MIN_DT && u.dt < MAX_DT) {
            return Err(Error::invalid(
                "run.dt",
                u.dt,
                format!(
                    "[{MIN_DT}, {MAX_DT}) s: from {MAX_DT} s on SUMO's IDM takes more than one \
                     internal iteration per step (idmStepping 0.25 s), and the traffic step here \
                     is SUMO's with one"
                ),
            ));
        }
        let g = &self.geometry;
        pos("geometry.vehicle_length", g.vehicle_length)?;
        pos("geometry.ramp_length", g.ramp_length)?;
        range("geometry.ramp_angle_deg", g.ramp_angle_deg, 0.0, 90.0)?;
        // The main road begins upstream of the junction (named here, not as
        // the junction's bound).
        less(
            "geometry.main_start",
            g.main_start,
            "geometry.junction_start",
            g.junction_start,
        )?;
        range(
            "geometry.junction_start",
            g.junction_start,
            (-g.ramp_length).max(g.main_start),
            0.0,
        )?;
        less(
            "geometry.junction_start",
            g.junction_start,
            "geometry.junction_end",
            g.junction_end,
        )?;
        range("geometry.junction_end", g.junction_end, 0.0, g.main_end)?;
        range(
            "geometry.junction_gap_offset",
            g.junction_gap_offset,
            0.0,
            g.vehicle_length,
        )?;
        pos("geometry.sensing_radius", g.sensing_radius)?;
        less(
            "geometry.main_start",
            g.main_start,
            "geometry.main_end",
            g.main_end,
        )?;
        range(
            "geometry.start_d",
            g.start_d,
            -g.ramp_length,
            g.junction_start,
        )?;
        // Success needs the whole vehicle past the junction.
        let clear = g.junction_end + g.vehicle_length;
        range_why(
            "geometry.success_d",
            g.success_d,
            clear,
            g.main_end,
            "from geometry.junction_end + geometry.vehicle_length (the vehicle's back off the \
             junction) to geometry.main_end",
        )?;

        let t = &self.traffic;
        pos("traffic.speed_limit", t.speed_limit)?;
        range(
            "traffic.arrival_rate",
            t.arrival_rate * self.run.dt,
            0.0,
            1.0,
        )
        .map_err(|_| {
            Error::invalid(
                "traffic.arrival_rate",
                t.arrival_rate,
                format!("[0, 1/run.dt] = [0, {}] per second", 1.0 / self.run.dt),
            )
        })?;
        pos("traffic.speed_factor_mean", t.speed_factor_mean)?;
        nonneg("traffic.speed_factor_std", t.speed_factor_std)?;
        pos("traffic.speed_factor_min", t.speed_factor_min)?;
        less(
            "traffic.speed_factor_min",
            t.speed_factor_min,
            "traffic.speed_factor_max",
            t.speed_factor_max,
        )?;
        if t.speed_factor_std == 0.0 {
            // Every draw is the mean, which must then lie within the bounds.
            let (lo, hi) = (t.speed_factor_min, t.speed_factor_max);
            range_why(
                "traffic.speed_factor_mean",
                t.speed_factor_mean,
                lo,
                hi,
                "traffic.speed_factor_min to _max when traffic.speed_factor_std = 0, which \
                 makes every factor the mean",
            )?;
        }
        range(
            "traffic.speed_factor_decimals",
            t.speed_factor_decimals as f64,
            0.0,
            12.0,
        )?;
        // Keys of their own: they do not follow the road's ends, so their
        // errors say which keys bound them.
        range_why(
            "traffic.insert_d",
            t.insert_d,
            g.main_start,
            g.main_end,
            "geometry.main_start to geometry.main_end (it does not move with them: SUMO's \
             departPos=\"base\" is main_start + vehicle_length + 0.1)",
        )?;
        range_why(
            "traffic.remove_d",
            t.remove_d,
            g.success_d,
            g.main_end,
            "geometry.success_d to geometry.main_end (it does not move with them: SUMO \
             removes a vehicle 0.1 m before the road's end)",
        )?;
        less(
            "traffic.insert_d",
            t.insert_d,
            "traffic.remove_d",
            t.remove_d,
        )?;
        steps_range("traffic.warmup_s", t.warmup_s, 0.0, u.dt)?;
        steps_range("traffic.buffer_s", t.buffer_s, 0.0, u.dt)?;
        range("traffic.max_vehicles", t.max_vehicles as f64, 4.0, 4096.0)?;
        range("traffic.max_queue", t.max_queue as f64, 1.0, 65536.0)?;

        let i = &self.idm;
        pos("idm.accel", i.accel)?;
        pos("idm.decel", i.decel)?;
        range("idm.emergency_decel", i.emergency_decel, i.decel, 1e3)?;
        nonneg("idm.tau", i.tau)?;
        nonneg("idm.min_gap", i.min_gap)?;
        pos("idm.delta", i.delta)?;

        let p = &self.phev;
        pos("phev.mass", p.mass)?;
        nonneg("phev.c_d", p.c_d)?;
        nonneg("phev.area", p.area)?;
        nonneg("phev.rho", p.rho)?;
        nonneg("phev.mu", p.mu)?;
        nonneg("phev.mu2", p.mu2)?;
        pos("phev.g", p.g)?;
        range("phev.theta", p.theta, -0.5, 0.5)?;
        for (name, v) in [
            ("phev.eta_t", p.eta_t),
            ("phev.eta_m", p.eta_m),
            ("phev.eta_g", p.eta_g),
            ("phev.eta_b", p.eta_b),
            ("phev.eta_chr", p.eta_chr),
        ] {
            range_open_low(name, v, 0.0, 1.0)?;
        }
        nonneg("phev.p_aux", p.p_aux)?;
        nonneg("phev.a1", p.a1)?;
        nonneg("phev.a2", p.a2)?;
        pos("phev.q_max", p.q_max)?;
        pos("phev.p_eng_max", p.p_eng_max)?;
        pos("phev.p_m_max", p.p_m_max)?;
        range("phev.p_g_min", p.p_g_min, f64::MIN, -1e-9)?;
        less("phev.p_b_min", p.p_b_min, "phev.p_b_max", p.p_b_max)?;
        range("phev.p_b_max", p.p_b_max, p.p_aux + 1e-9, f64::MAX)?;
        range("phev.p_b_min", p.p_b_min, f64::MIN, p.p_aux - 1e-9)?;
        range("phev.p_brk_min", p.p_brk_min, f64::MIN, 0.0)?;
        nonneg("phev.k_f", p.k_f)?;
        nonneg("phev.k_e", p.k_e)?;
        pos("phev.v_floor", p.v_floor)?;
        if !p.limits && self.run.approach != Approach::SeqAccel {
            return Err(Error::invalid(
                "phev.limits",
                false,
                format!(
                    "true under {} (lifting the limits is defined for seq-accel only: the other \
                     approaches' actions are mapped onto the limited power ranges)",
                    self.run.approach
                ),
            ));
        }
        // The battery model needs V_oc² − 4 R_b P_b ≥ 0 and R_b > 0 over SOC ∈ [0, 1].
        for k in 0..=100 {
            let soc = k as f64 / 100.0;
            let voc = p.b1 * soc * soc + p.b2 * soc + p.b3;
            let rb = p.c1 * soc * soc + p.c2 * soc + p.c3;
            if rb <= 0.0 || voc <= 0.0 || voc * voc < 4.0 * rb * p.p_b_max {
                return Err(Error::invalid(
                    "phev.b1..b3/c1..c3",
                    format!("SOC {soc}: V_oc {voc:.3} V, R_b {rb:.4} Ω"),
                    "V_oc > 0, R_b > 0 and V_oc² ≥ 4·R_b·P_b,max for every SOC in [0, 1]"
                        .to_string(),
                ));
            }
        }

        let r = &self.reward;
        for (name, v) in [
            ("reward.w_m", r.w_m),
            ("reward.w_b", r.w_b),
            ("reward.w_j", r.w_j),
            ("reward.w_c", r.w_c),
        ] {
            nonneg(name, v)?;
        }
        pos("reward.dv_max", r.dv_max)?;
        nonneg("reward.jerk_comfort", r.jerk_comfort)?;
        pos("reward.a_norm", r.a_norm)?;
        finite("reward.r_stop", r.r_stop)?;
        finite("reward.r_collision", r.r_collision)?;
        finite("reward.r_success", r.r_success)?;
        nonneg("reward.collision_gap", r.collision_gap)?;
        nonneg("reward.w_gap", r.w_gap)?;
        less(
            "reward.collision_gap",
            r.collision_gap,
            "reward.gap_margin",
            r.gap_margin,
        )?;
        finite("reward.gap_zone_d", r.gap_zone_d)?;
        sensing(self)?;
        let jmax = (self.idm.accel + self.reward.a_norm) / self.run.dt;
        range("reward.jerk_comfort", r.jerk_comfort, 0.0, jmax - 1e-9)?;

        let s = &self.sac;
        range("sac.hidden", s.hidden as f64, 1.0, 4096.0)?;
        less(
            "sac.log_std_min",
            s.log_std_min,
            "sac.log_std_max",
            s.log_std_max,
        )?;
        range("sac.tau", s.tau, 0.0, 1.0)?;
        range("sac.gamma", s.gamma, 0.0, 1.0)?;
        range_open_low("sac.lr", s.lr, 0.0, 1.0)?;
        range("sac.batch_size", s.batch_size as f64, 1.0, 1e6)?;
        if s.batch_norm && s.batch_size < 2 {
            return Err(Error::invalid(
                "sac.batch_size",
                s.batch_size,
                "≥ 2 with sac.batch_norm = true (batch statistics)".into(),
            ));
        }
        range(
            "sac.buffer_size",
            s.buffer_size as f64,
            s.batch_size as f64,
            1e9,
        )?;
        range("sac.updates_per_step", s.updates_per_step, 0.0, 1e3)?;
        pos("sac.init_alpha", s.init_alpha)?;
        range("sac.actor_ema_horizon", s.actor_ema_horizon, 0.0, 1e12)?;
        if !s.target_entropy.is_nan() {
            finite("sac.target_entropy", s.target_entropy)?;
        }

        range("run.steps", u.steps as f64, 1.0, 1e12)?;
        range("run.envs", u.envs as f64, 1.0, MAX_ENVS as f64)?;
        pos("run.episode_s", u.episode_s)?;
        steps_range("run.episode_s", u.episode_s, 0.0, u.dt)?;
        range("run.init_speed_min", u.init_speed_min, 0.1, 1e3)?;
        range(
            "run.init_speed_max",
            u.init_speed_max,
            u.init_speed_min,
            1e3,
        )?;
        range("run.init_soc_min", u.init_soc_min, 0.0, 1.0)?;
        range("run.init_soc_max", u.init_soc_max, u.init_soc_min, 1.0)?;
        if u.validate_every > 0 {
            range(
                "run.validate_episodes",
                u.validate_episodes as f64,
                1.0,
                1e9,
            )?;
        }
        Ok(())
    }
}

/// The shortest time step \[s] (SUMO's step length is given in
/// milliseconds).
pub const MIN_DT: f64 = 0.001;
/// The time step \[s] from which SUMO's IDM iterates more than once per step
/// (`max(1, int(dt / idmStepping + 0.5))` with idmStepping 0.25 s): the
/// steps allowed are shorter.
pub const MAX_DT: f64 = 0.375;
/// Most environments of one batch (`run.envs`, the Python package's
/// `num_envs`).
pub const MAX_ENVS: usize = 10_000_000;
/// Most steps of run.dt in a warm-up, a buffer or an episode: bounds that no
/// study comes near, so that a mistyped duration is refused instead of
/// running for days.
pub const MAX_PHASE_STEPS: f64 = 1e6;

/// A duration \[s] in [lo, MAX_PHASE_STEPS·dt] and a whole number of steps
/// of `dt` (within rounding, as a trajectory file's times).
fn steps_range(field: &str, v: f64, lo: f64, dt: f64) -> Result<()> {
    let hi = MAX_PHASE_STEPS * dt;
    range(field, v, lo, hi).map_err(|_| {
        Error::invalid(
            field,
            v,
            format!(
                "{} s, at most {MAX_PHASE_STEPS:e} steps of run.dt = {dt} s",
                fmt_range("[", lo, hi)
            ),
        )
    })?;
    let k = (v / dt).round();
    if (v - k * dt).abs() > 1e-6 * dt {
        let below = (v / dt).floor().max(1.0);
        return Err(Error::invalid(
            field,
            v,
            format!(
                "a whole number of steps of run.dt = {dt} s (e.g. {} or {} s)",
                round9(below * dt),
                round9((below + 1.0) * dt)
            ),
        ));
    }
    Ok(())
}

/// `x` rounded to 9 decimals, for messages (0.30000000000000004 → 0.3).
fn round9(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

/// The sensing circle must reach the main road from the start and, there
/// already, cover the gaps the collision and near-miss rules measure
/// (docs/MODEL.md §1, §6): else those rules would miss real vehicles.
fn sensing(c: &Config) -> Result<()> {
    let g = &c.geometry;
    let y0 = g.start_d.abs() * g.ramp_angle_deg.to_radians().sin();
    let reach = g.vehicle_length + c.reward.gap_margin.max(c.reward.collision_gap);
    let need = y0.hypot(reach);
    if g.sensing_radius >= need {
        return Ok(());
    }
    Err(Error::invalid(
        "geometry.sensing_radius",
        g.sensing_radius,
        format!(
            "≥ {need:.3} m: from the start ({y0:.3} m off the main road) the circle must cover \
             geometry.vehicle_length + reward.gap_margin = {reach} m along it, the farthest gap \
             the collision and near-miss rules read"
        ),
    ))
}

fn finite(field: &str, v: f64) -> Result<()> {
    range(field, v, f64::MIN, f64::MAX)
}
fn pos(field: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(field, v, "> 0".to_string()))
    }
}
fn nonneg(field: &str, v: f64) -> Result<()> {
    range(field, v, 0.0, f64::MAX)
}
fn range(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, fmt_range("[", lo, hi)))
    }
}
/// [`range`] with the reason for its bounds after them.
fn range_why(field: &str, v: f64, lo: f64, hi: f64, why: &str) -> Result<()> {
    range(field, v, lo, hi)
        .map_err(|_| Error::invalid(field, v, format!("{}, {why}", fmt_range("[", lo, hi))))
}
fn range_open_low(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v > lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, v, fmt_range("(", lo, hi)))
    }
}
fn less(a: &str, va: f64, b: &str, vb: f64) -> Result<()> {
    if va.is_finite() && vb.is_finite() && va < vb {
        Ok(())
    } else {
        Err(Error::invalid(a, va, format!("< {b} = {vb}")))
    }
}
fn fmt_range(open: &str, lo: f64, hi: f64) -> String {
    let f = |x: f64| {
        if x == f64::MAX {
            "∞".to_string()
        } else if x == f64::MIN {
            "−∞".to_string()
        } else {
            format!("{x}")
        }
    };
    format!("{open}{}, {}]", f(lo), f(hi))
}
