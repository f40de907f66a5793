//! SUMO 1.28's Intelligent Driver Model, exactly as SUMO steps it (docs/MODEL.md §2).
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
//!
//! Speed: SUMO divides three times per vehicle and step (v/v0, the
//! /(2√(ab)) term and s*²/s²). Division is the bottleneck of the vectorised
//! lane step, so the first two are multiplications by reciprocals computed
//! once (1/v0 per vehicle at insertion, 1/(2√(ab)) per road). That moves a
//! result by at most an ulp or so; against SUMO's own output the replay stays
//! within 1e-12 m (tests/sumo_replay.rs). The insertion check keeps SUMO's
//! exact division.

use crate::config::Idm;

/// `NUMERICAL_EPS` of SUMO: the gap floor in the IDM \[m].
pub const GAP_EPS: f64 = 0.001;
/// Gap to the virtual leader of a free vehicle in SUMO's `freeSpeed` \[m].
pub const FREE_GAP: f64 = 1e6;

/// max(a, b) for non-NaN inputs: a bare compare-select, which lowers to one
/// `maxpd` (`f64::max` also orders NaN and costs a blend in vector loops).
#[inline(always)]
pub(crate) fn fmax(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// min(a, b) for non-NaN inputs (see [`fmax`]).
#[inline(always)]
pub(crate) fn fmin(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// 1/max(v0, 0.001): the reciprocal desired speed the IDM multiplies by
/// (SUMO divides by max(NUMERICAL_EPS, v0)) [s/m].
#[inline(always)]
pub fn inv_speed(v0: f64) -> f64 {
    1.0 / fmax(v0, GAP_EPS)
}

/// IDM constants derived once from [`Idm`] and Δt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdmConsts {
    /// Maximum acceleration a [m/s²].
    pub accel: f64,
    /// 2·sqrt(a·b) [m/s²].
    pub two_sqrt_ab: f64,
    /// 1 / (2·sqrt(a·b)) [s²/m].
    pub inv_two_sqrt_ab: f64,
    /// Time headway T \[s].
    pub tau: f64,
    /// Minimum gap s0 \[m].
    pub min_gap: f64,
    /// Exponent δ.
    pub delta: f64,
    /// Speed lost per step at emergency deceleration, b_e·Δt [m/s].
    pub emergency_dv: f64,
    /// Time step Δt \[s].
    pub dt: f64,
    /// 1/Δt [1/s], computed once (the lane step multiplies by it for the
    /// reported acceleration; a division per step would share the divider
    /// with the IDM's one division per vehicle).
    pub inv_dt: f64,
}

impl IdmConsts {
    /// Derive the constants; parameters were validated with the config.
    pub fn new(p: &Idm, dt: f64) -> Self {
        Self {
            accel: p.accel,
            two_sqrt_ab: 2.0 * (p.accel * p.decel).sqrt(),
            inv_two_sqrt_ab: 1.0 / (2.0 * (p.accel * p.decel).sqrt()),
            tau: p.tau,
            min_gap: p.min_gap,
            delta: p.delta,
            emergency_dv: p.emergency_decel * dt,
            dt,
            inv_dt: 1.0 / dt,
        }
    }

    /// (v/v0)^δ from the reciprocal `inv_v0` = 1/max(v0, 0.001), with the
    /// fast path for SUMO's δ = 4 selected by `D4` (kept a compile-time
    /// choice so that no `pow` call is if-converted into the vectorised
    /// loops).
    #[inline(always)]
    fn speed_term<const D4: bool>(&self, v: f64, inv_v0: f64) -> f64 {
        let r = v * inv_v0;
        if D4 {
            let r2 = r * r;
            r2 * r2
        } else {
            r.powf(self.delta)
        }
    }

    /// SUMO's planned speed v_pos behind a leader at bumper gap `gap` \[m]
    /// moving at `v_l` [m/s], for a vehicle at `v` with desired speed `v0`.
    #[inline(always)]
    pub fn follow_vpos(&self, v: f64, v0: f64, v_l: f64, gap: f64) -> f64 {
        let inv_v0 = inv_speed(v0);
        if self.delta == 4.0 {
            self.follow_vpos_inv::<true>(v, inv_v0, v_l, gap)
        } else {
            self.follow_vpos_inv::<false>(v, inv_v0, v_l, gap)
        }
    }

    /// [`IdmConsts::follow_vpos`] from the reciprocal desired speed
    /// ([`inv_speed`]); this is the form the lane step vectorises.
    #[inline(always)]
    pub fn follow_vpos_inv<const D4: bool>(&self, v: f64, inv_v0: f64, v_l: f64, gap: f64) -> f64 {
        let s_star = self.min_gap + fmax(v * self.tau + v * (v - v_l) * self.inv_two_sqrt_ab, 0.0);
        let s = fmax(gap, GAP_EPS);
        let acc =
            self.accel * (1.0 - self.speed_term::<D4>(v, inv_v0) - (s_star * s_star) / (s * s));
        fmax(v + acc * self.dt, 0.0)
    }

    /// SUMO's planned speed on a free road (virtual leader 1e6 m ahead at v0,
    /// no minimum gap).
    #[inline(always)]
    pub fn free_vpos(&self, v: f64, v0: f64) -> f64 {
        self.free_vpos_inv(v, v0, inv_speed(v0))
    }

    /// [`IdmConsts::free_vpos`] with the reciprocal desired speed given.
    #[inline(always)]
    pub fn free_vpos_inv(&self, v: f64, v0: f64, inv_v0: f64) -> f64 {
        let s_star = fmax(v * self.tau + v * (v - v0) * self.inv_two_sqrt_ab, 0.0);
        let acc = if self.delta == 4.0 {
            self.speed_term::<true>(v, inv_v0)
        } else {
            self.speed_term::<false>(v, inv_v0)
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
    /// gap *beyond the minimum gap* must be at least this \[m].
    #[inline]
    pub fn insertion_gap(&self, v: f64, v_l: f64) -> f64 {
        (v * self.tau + v * (v - v_l) / self.two_sqrt_ab).max(0.0)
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
    fn insertion_gap_is_headway_at_equal_speeds() {
        let c = consts();
        assert!((c.insertion_gap(29.0, 29.0) - 29.0).abs() < 1e-12);
        assert!(c.insertion_gap(29.0, 35.0) < 29.0);
    }
}
