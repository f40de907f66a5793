//! SUMO 1.28's Intelligent Driver Model, exactly as SUMO steps it (SPEC.md §2).
//!
//! SUMO's `MSCFModel_IDM::_v` with one internal iteration (`idmStepping`
//! 0.25 s > Δt = 0.1 s), followed by `MSCFModel::finalizeSpeed`:
//!
//! * follow:  s* = s0 + max(0, v·T + v·(v − v_l)/(2√(ab))),
//!   acc = a·[1 − (v/v0)^δ − (s*/max(s, 0.001))²], s = bumper-to-bumper gap;
//! * free road (no leader): SUMO's `freeSpeed` calls `_v` with a gap of 1e6 m
//!   to a leader at v0 *without* the minimum gap on either side, leaving the
//!   ≈ 1e-9 m/s² term visible in SUMO's output;
//! * v_pos = max(0, v + acc·Δt); v_hi = min(v_pos, v0);
//!   v_lo = max(0, v − b_emergency·Δt); v_new = max(v_lo, v_hi);
//! * Euler position update d_new = d + v_new·Δt; reported a = (v_new − v)/Δt.
//!
//! Several leaders (the direct one, the merging vehicle's projection) are
//! combined by taking the smallest v_pos, which is what SUMO does with its
//! `vSafe = min(...)` before finalising.

use crate::config::Idm;

/// `NUMERICAL_EPS` of SUMO: the gap floor in the IDM [m].
pub const GAP_EPS: f64 = 0.001;
/// Gap to the virtual leader of a free vehicle in SUMO's `freeSpeed` [m].
pub const FREE_GAP: f64 = 1e6;

/// max(a, b) for non-NaN inputs: a bare compare-select, which lowers to one
/// `maxpd` (`f64::max` also orders NaN and costs a blend in vector loops).
#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// min(a, b) for non-NaN inputs (see [`fmax`]).
#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// IDM constants derived once from [`Idm`] and Δt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmConsts {
    /// Maximum acceleration a [m/s²].
    pub accel: f64,
    /// 2·sqrt(a·b) [m/s²].
    pub two_sqrt_ab: f64,
    /// Time headway T [s].
    pub tau: f64,
    /// Minimum gap s0 [m].
    pub min_gap: f64,
    /// Exponent δ.
    pub delta: f64,
    /// Speed lost per step at emergency deceleration, b_e·Δt [m/s].
    pub emergency_dv: f64,
    /// Time step Δt [s].
    pub dt: f64,
}

impl IdmConsts {
    /// Derive the constants; parameters were validated with the config.
    pub fn new(p: &Idm, dt: f64) -> Self {
        Self {
            accel: p.accel,
            two_sqrt_ab: 2.0 * (p.accel * p.decel).sqrt(),
            tau: p.tau,
            min_gap: p.min_gap,
            delta: p.delta,
            emergency_dv: p.emergency_decel * dt,
            dt,
        }
    }

    /// (v/v0)^δ, with the fast path for SUMO's δ = 4 selected by `D4` (kept a
    /// compile-time choice so that no `pow` call is if-converted into the
    /// vectorised loops).
    #[inline(always)]
    fn speed_term<const D4: bool>(&self, v: f64, v0: f64) -> f64 {
        let r = v / fmax(v0, GAP_EPS);
        if D4 {
            let r2 = r * r;
            r2 * r2
        } else {
            r.powf(self.delta)
        }
    }

    /// SUMO's planned speed v_pos behind a leader at bumper gap `gap` [m]
    /// moving at `v_l` [m/s], for a vehicle at `v` with desired speed `v0`.
    #[inline(always)]
    pub fn follow_vpos(&self, v: f64, v0: f64, v_l: f64, gap: f64) -> f64 {
        if self.delta == 4.0 {
            self.follow_vpos_d::<true>(v, v0, v_l, gap)
        } else {
            self.follow_vpos_d::<false>(v, v0, v_l, gap)
        }
    }

    #[inline(always)]
    fn follow_vpos_d<const D4: bool>(&self, v: f64, v0: f64, v_l: f64, gap: f64) -> f64 {
        let s_star = self.min_gap + fmax(v * self.tau + v * (v - v_l) / self.two_sqrt_ab, 0.0);
        let s = fmax(gap, GAP_EPS);
        let acc = self.accel * (1.0 - self.speed_term::<D4>(v, v0) - (s_star * s_star) / (s * s));
        fmax(v + acc * self.dt, 0.0)
    }

    /// SUMO's planned speed on a free road (virtual leader 1e6 m ahead at v0,
    /// no minimum gap).
    #[inline(always)]
    pub fn free_vpos(&self, v: f64, v0: f64) -> f64 {
        let s_star = fmax(v * self.tau + v * (v - v0) / self.two_sqrt_ab, 0.0);
        let acc = if self.delta == 4.0 {
            self.speed_term::<true>(v, v0)
        } else {
            self.speed_term::<false>(v, v0)
        };
        let acc = self.accel * (1.0 - acc - (s_star * s_star) / (FREE_GAP * FREE_GAP));
        fmax(v + acc * self.dt, 0.0)
    }

    /// Finalise a planned speed: cap at v0, never brake harder than the
    /// emergency deceleration, never negative.
    #[inline(always)]
    pub fn finalize(&self, v: f64, v0: f64, vpos: f64) -> f64 {
        let v_hi = fmin(vpos, v0);
        let v_lo = fmax(v - self.emergency_dv, 0.0);
        fmax(v_lo, v_hi)
    }

    /// Speed-safety gap SUMO's IDM demands for inserting a vehicle at `v`
    /// behind a leader at `v_l` (`MSCFModel_IDM::insertionFollowSpeed`): the
    /// gap *beyond the minimum gap* must be at least this [m].
    #[inline]
    pub fn insertion_gap(&self, v: f64, v_l: f64) -> f64 {
        (v * self.tau + v * (v - v_l) / self.two_sqrt_ab).max(0.0)
    }
}

/// Plan the next speeds of one lane's vehicles, front first (index 0 is the
/// most downstream vehicle, index i−1 leads index i), from the old state.
/// Writes the planned (not yet finalised) v_pos of every vehicle into
/// `vpos[..d.len()]`. `length` is the vehicle length [m].
#[inline(always)]
pub fn plan_lane(c: &IdmConsts, length: f64, d: &[f64], v: &[f64], v0: &[f64], vpos: &mut [f64]) {
    if c.delta == 4.0 {
        plan_lane_d::<true>(c, length, d, v, v0, vpos)
    } else {
        plan_lane_d::<false>(c, length, d, v, v0, vpos)
    }
}

#[inline(always)]
fn plan_lane_d<const D4: bool>(
    c: &IdmConsts,
    length: f64,
    d: &[f64],
    v: &[f64],
    v0: &[f64],
    vpos: &mut [f64],
) {
    let n = d.len();
    if n == 0 {
        return;
    }
    let (d, v, v0, vpos) = (&d[..n], &v[..n], &v0[..n], &mut vpos[..n]);
    vpos[0] = c.free_vpos(v[0], v0[0]);
    // Leader of i is i − 1; all slices have length n, so the index loop
    // carries no bounds checks and vectorises.
    for i in 1..n {
        vpos[i] = c.follow_vpos_d::<D4>(v[i], v0[i], v[i - 1], d[i - 1] - length - d[i]);
    }
}

/// Finalise planned speeds and move: v ← finalize(v_pos), a ← Δv/Δt,
/// d ← d + v·Δt. `vpos` holds the plan of [`plan_lane`] (possibly lowered by
/// extra leaders).
#[inline(always)]
pub fn move_lane(
    c: &IdmConsts,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
    vpos: &[f64],
) {
    let n = d.len();
    let inv_dt = 1.0 / c.dt;
    let (v, a, v0, vpos) = (&mut v[..n], &mut a[..n], &v0[..n], &vpos[..n]);
    for i in 0..n {
        let vn = c.finalize(v[i], v0[i], vpos[i]);
        a[i] = (vn - v[i]) * inv_dt;
        v[i] = vn;
        d[i] += vn * c.dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn consts() -> IdmConsts {
        IdmConsts::new(&Idm::default(), 0.1)
    }

    #[test]
    fn free_term_matches_sumo_sample() {
        // SUMO sample, main.0 at t = 1.0: v0 = 26.926996, a = −1.88517645938191e-09.
        let c = consts();
        let v0 = 26.926996;
        let vp = c.free_vpos(v0, v0);
        let a = (c.finalize(v0, v0, vp) - v0) / 0.1;
        assert!((a - -1.88517645938191e-09).abs() < 1e-15, "{a:e}");
    }

    #[test]
    fn empty_road_approaches_desired_speed() {
        let c = consts();
        let (mut d, mut v, mut a) = (vec![0.0], vec![10.0], vec![0.0]);
        let v0 = vec![30.0];
        let mut vp = vec![0.0];
        for _ in 0..600 {
            plan_lane(&c, 5.0, &d, &v, &v0, &mut vp);
            move_lane(&c, &mut d, &mut v, &mut a, &v0, &vp);
            assert!(v[0] <= 30.0 && a[0] <= 2.6 + 1e-12);
        }
        assert!((v[0] - 30.0).abs() < 0.3, "{}", v[0]);
    }

    #[test]
    fn follower_never_hits_stopped_leader() {
        let c = consts();
        // Leader stopped at 100 m; follower at 29 m/s from 0 m: emergency braking must suffice.
        let mut d = vec![100.0, 0.0];
        let mut v = vec![0.0, 25.0];
        let mut a = vec![0.0; 2];
        let v0 = vec![1e-9, 29.0];
        let mut vp = vec![0.0; 2];
        for _ in 0..600 {
            plan_lane(&c, 5.0, &d, &v, &v0, &mut vp);
            move_lane(&c, &mut d, &mut v, &mut a, &v0, &vp);
            let gap = d[0] - 5.0 - d[1];
            assert!(gap > 0.0, "collision: gap {gap}");
            assert!(a[1] >= -9.0 - 1e-9);
        }
        assert!(v[1] < 0.5 && d[0] - 5.0 - d[1] < 5.0);
    }

    #[test]
    fn insertion_gap_is_headway_at_equal_speeds() {
        let c = consts();
        assert!((c.insertion_gap(29.0, 29.0) - 29.0).abs() < 1e-12);
        assert!(c.insertion_gap(29.0, 35.0) < 29.0);
    }
}
