//! Energy management: from a policy action or a physical demand to a power split
//! and one whole vehicle step (docs/MODEL.md §4; paper Eqn. 10 for co-opt, Section V
//! for the sequential approaches and blended charge-depleting).
//!
//! * **co-opt** — action `[P_eng, P_cb]`: P_eng ∈ [0, P_eng,max], P_cb ∈
//!   [P_mg,min + P_brk,min, P_mg,max]; regeneration before friction
//!   ([`Powertrain::split_coopt`]).
//! * **seq-power** — action `P_d` ∈ [P_mg,min + P_brk,min, P_eng,max + P_mg,max];
//!   blended CD ([`Powertrain::split_blended_cd`]).
//! * **seq-accel** — action `a_d` ∈ [a_min, a_max] (default [−4.5, 2.6] m/s²);
//!   P_d from inverse dynamics, clipped to the P_d range (then the step is
//!   *saturated*), then blended CD.
//!
//! Action map: each action component x ∈ [−1, 1] maps affinely to
//! lo + (x + 1)/2·(hi − lo). Components outside [−1, 1] are clipped, and a NaN
//! component maps to −1 (`f64::max` ignores NaN), so a step never yields NaN.
//! [`Powertrain::action_for_accel`] is the inverse map for baseline controllers.
//!
//! Every split recomputes P_d = P_eng + P_mg + P_fbk from its parts, so the
//! power balance (Eqn. 1) holds to the last bit.

use super::{Demand, PowerStep, Powertrain, Split};
use crate::config::Approach;

/// Affine map of an action component x ∈ [−1, 1] (clipped; NaN → −1) to [lo, hi].
#[inline]
#[allow(clippy::manual_clamp)] // max/min on purpose: unlike clamp they send NaN to a bound
pub fn action_to_range(x: f32, lo: f64, hi: f64) -> f64 {
    let x = f64::from(x).max(-1.0).min(1.0);
    lo + (x + 1.0) * 0.5 * (hi - lo)
}

/// Inverse of [`action_to_range`]: a physical value in [lo, hi] to x ∈ [−1, 1] (clipped).
#[inline]
#[allow(clippy::manual_clamp)] // max/min on purpose: unlike clamp they send NaN to a bound
pub fn range_to_action(y: f64, lo: f64, hi: f64) -> f32 {
    ((2.0 * (y - lo) / (hi - lo) - 1.0).max(-1.0).min(1.0)) as f32
}

impl Powertrain {
    /// Co-opt split (Eqn. 10) of an engine power `p_eng` \[W] and a combined power
    /// `p_cb` = P_mg + P_fbk \[W], each first clamped to its range. P_cb ≥ 0 drives
    /// the motor; P_cb < 0 regenerates first (down to P_mg,min) and brakes by
    /// friction only for the rest.
    #[inline]
    pub fn split_coopt(&self, p_eng: f64, p_cb: f64) -> Split {
        let (cb_lo, cb_hi) = self.p_cb_range();
        let p_eng = p_eng.max(0.0).min(self.p_eng_max);
        let p_cb = p_cb.max(cb_lo).min(cb_hi);
        let (p_mg, p_fbk) = if p_cb >= 0.0 {
            (p_cb.min(self.p_mg_max), 0.0)
        } else {
            let p_mg = p_cb.max(self.p_mg_min);
            (p_mg, (p_cb - p_mg).max(self.p_brk_min))
        };
        self.split_of(p_eng, p_mg, p_fbk)
    }

    /// Blended charge-depleting split of a power demand `p_d` \[W] (first clamped to
    /// [`Powertrain::p_d_range`]). If P_d ≤ P_mg,max the engine is off (P_d < 0:
    /// regeneration first, then friction); otherwise the engine supplies
    /// min(P_d, P_eng,max) and the motor the rest, up to P_mg,max.
    #[inline]
    pub fn split_blended_cd(&self, p_d: f64) -> Split {
        let (lo, hi) = self.p_d_range();
        let p_d = p_d.max(lo).min(hi);
        if p_d <= self.p_mg_max {
            if p_d >= 0.0 {
                self.split_of(0.0, p_d, 0.0)
            } else {
                let p_mg = p_d.max(self.p_mg_min);
                self.split_of(0.0, p_mg, (p_d - p_mg).max(self.p_brk_min))
            }
        } else {
            let p_eng = p_d.min(self.p_eng_max);
            let p_mg = (p_d - p_eng).min(self.p_mg_max);
            self.split_of(p_eng, p_mg, 0.0)
        }
    }

    /// Assemble a split from its parts: P_d as their sum, P_b from P_mg.
    #[inline]
    fn split_of(&self, p_eng: f64, p_mg: f64, p_fbk: f64) -> Split {
        Split {
            p_d: p_eng + p_mg + p_fbk,
            p_eng,
            p_mg,
            p_fbk,
            p_b: self.battery_power(p_mg),
        }
    }

    /// Everything that follows from a split at speed `v` [m/s] and `soc` [-].
    #[inline]
    fn finish(
        &self,
        split: Split,
        v: f64,
        soc: f64,
        saturated: bool,
        accel_demand: f64,
    ) -> PowerStep {
        let fuel_rate = self.fuel_rate(split.p_eng);
        let soc_rate = self.soc_rate(soc, split.p_b);
        PowerStep {
            split,
            accel: self.accel(v, split.p_d),
            fuel_rate,
            soc_rate,
            soc_new: self.soc_next(soc, soc_rate),
            cost_fuel: self.cost_fuel(fuel_rate),
            cost_elec: self.cost_elec(split.p_b),
            saturated,
            accel_demand,
        }
    }

    /// Blended CD without the engine's and the friction brake's caps, for a
    /// demand outside [`Powertrain::p_d_range`] with `phev.limits = false`:
    /// the motor-generator works at its effective limit and the engine (above)
    /// or the friction brake (below) takes the rest, so P_d is achieved.
    #[inline]
    fn split_unlimited(&self, p_d: f64) -> Split {
        if p_d > 0.0 {
            self.split_of(p_d - self.p_mg_max, self.p_mg_max, 0.0)
        } else {
            self.split_of(0.0, self.p_mg_min, p_d - self.p_mg_min)
        }
    }

    /// Seq-accel from a physical acceleration demand `a_d` [m/s²]: inverse dynamics,
    /// clip to the P_d range (saturation), blended CD. With `phev.limits =
    /// false` a demand outside the range is not clipped ([`Self::split_unlimited`])
    /// but still flagged as saturated.
    #[inline]
    fn step_accel_demand(&self, a_d: f64, v: f64, soc: f64) -> PowerStep {
        let (lo, hi) = self.p_d_range();
        let p_d = self.inverse_power(v, a_d);
        let saturated = !(p_d >= lo && p_d <= hi);
        let split = if saturated && !self.params.limits && p_d.is_finite() {
            self.split_unlimited(p_d)
        } else {
            self.split_blended_cd(p_d)
        };
        self.finish(split, v, soc, saturated, a_d)
    }

    /// One co-opt step from an action `[x_eng, x_cb]` ∈ [−1, 1]².
    #[inline]
    pub fn step_coopt(&self, action: &[f32], v: f64, soc: f64) -> PowerStep {
        let (cb_lo, cb_hi) = self.p_cb_range();
        let p_eng = action_to_range(action[0], 0.0, self.p_eng_max);
        let p_cb = action_to_range(action[1], cb_lo, cb_hi);
        self.finish(self.split_coopt(p_eng, p_cb), v, soc, false, f64::NAN)
    }

    /// One seq-power step from an action `[x_d]` ∈ [−1, 1].
    #[inline]
    pub fn step_seq_power(&self, action: &[f32], v: f64, soc: f64) -> PowerStep {
        let (lo, hi) = self.p_d_range();
        let p_d = action_to_range(action[0], lo, hi);
        self.finish(self.split_blended_cd(p_d), v, soc, false, f64::NAN)
    }

    /// One seq-accel step from an action `[x_a]` ∈ [−1, 1].
    #[inline]
    pub fn step_seq_accel(&self, action: &[f32], v: f64, soc: f64) -> PowerStep {
        let a_d = action_to_range(action[0], self.a_min, self.a_max);
        self.step_accel_demand(a_d, v, soc)
    }

    /// One whole step for one vehicle: `action` ∈ [−1, 1]^act_dim (at least
    /// `approach.act_dim()` values), speed `v` [m/s], `soc` [-].
    #[inline]
    pub fn step(&self, approach: Approach, action: &[f32], v: f64, soc: f64) -> PowerStep {
        debug_assert!(action.len() >= approach.act_dim());
        match approach {
            Approach::CoOpt => self.step_coopt(action, v, soc),
            Approach::SeqPower => self.step_seq_power(action, v, soc),
            Approach::SeqAccel => self.step_seq_accel(action, v, soc),
        }
    }

    /// One whole step from a physical demand (see [`Demand`] for the clipping rules).
    #[inline]
    pub fn step_demand(&self, demand: Demand, v: f64, soc: f64) -> PowerStep {
        match demand {
            Demand::Accel(a_d) => self.step_accel_demand(a_d, v, soc),
            Demand::Power(p_d) => {
                let (lo, hi) = self.p_d_range();
                let saturated = !(p_d >= lo && p_d <= hi);
                self.finish(self.split_blended_cd(p_d), v, soc, saturated, f64::NAN)
            }
            Demand::Split { p_eng, p_cb } => {
                self.finish(self.split_coopt(p_eng, p_cb), v, soc, false, f64::NAN)
            }
        }
    }

    /// The action of `approach` that realises acceleration `a` [m/s²] at speed `v`
    /// [m/s] as closely as the limits allow (inverse of the action map, clipped).
    /// Co-opt receives the blended-CD split of the inverse-dynamics power.
    /// Writes `approach.act_dim()` values into `out`.
    #[inline]
    pub fn action_for_accel(&self, approach: Approach, v: f64, a: f64, out: &mut [f32]) {
        match approach {
            Approach::SeqAccel => out[0] = range_to_action(a, self.a_min, self.a_max),
            Approach::SeqPower => {
                let (lo, hi) = self.p_d_range();
                out[0] = range_to_action(self.inverse_power(v, a), lo, hi);
            }
            Approach::CoOpt => {
                let s = self.split_blended_cd(self.inverse_power(v, a));
                let (cb_lo, cb_hi) = self.p_cb_range();
                out[0] = range_to_action(s.p_eng, 0.0, self.p_eng_max);
                out[1] = range_to_action(s.p_mg + s.p_fbk, cb_lo, cb_hi);
            }
        }
    }

    /// [`Powertrain::step`] over a batch: `actions` is n × act_dim row-major,
    /// `v`, `soc` and `out` have n entries. Serial, allocation-free; co-opt rows go four at a time
    /// (`coopt_x4`: the same bits as one by one).
    ///
    /// Always inlined: the environment's step calls this, and so the
    /// four-row stages compile with its AVX2 target features (four f64
    /// lanes per vector, not two).
    ///
    /// # Panics
    /// If the slice lengths disagree (a caller bug).
    #[inline(always)]
    pub fn step_batch(
        &self,
        approach: Approach,
        actions: &[f32],
        v: &[f64],
        soc: &[f64],
        out: &mut [PowerStep],
    ) {
        let k = approach.act_dim();
        let n = out.len();
        assert!(
            actions.len() == n * k && v.len() == n && soc.len() == n,
            "step_batch: {} actions (act_dim {k}), {} speeds, {} SOCs, {n} outputs",
            actions.len(),
            v.len(),
            soc.len()
        );
        // Co-opt takes four rows at a time (lane-wise, so the compiler can
        // keep each stage in one vector) and the remainder one by one.
        let r0 = if approach == Approach::CoOpt {
            let groups = n / 4;
            for g in 0..groups {
                let r = 4 * g;
                let act = std::array::from_fn(|j| [actions[2 * (r + j)], actions[2 * (r + j) + 1]]);
                let vv = std::array::from_fn(|j| v[r + j]);
                let ss = std::array::from_fn(|j| soc[r + j]);
                out[r..r + 4].copy_from_slice(&self.step_coopt_x4(act, vv, ss));
            }
            4 * groups
        } else {
            0
        };
        let rows = out[r0..]
            .iter_mut()
            .zip(actions[r0 * k..].chunks_exact(k))
            .zip(v[r0..].iter().zip(&soc[r0..]));
        match approach {
            Approach::CoOpt => {
                for ((o, a), (&v, &s)) in rows {
                    *o = self.step_coopt(a, v, s);
                }
            }
            Approach::SeqPower => {
                for ((o, a), (&v, &s)) in rows {
                    *o = self.step_seq_power(a, v, s);
                }
            }
            Approach::SeqAccel => {
                for ((o, a), (&v, &s)) in rows {
                    *o = self.step_seq_accel(a, v, s);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Phev;

    fn pt() -> Powertrain {
        Powertrain::new(&Phev::default(), 0.1).unwrap()
    }

    #[test]
    fn coopt_regenerates_before_friction() {
        let pt = pt();
        // Small braking: all regenerative.
        let s = pt.split_coopt(0.0, -10_000.0);
        assert_eq!((s.p_mg, s.p_fbk), (-10_000.0, 0.0));
        assert!((s.p_b - (-10_000.0 * 0.9 + 300.0)).abs() < 1e-9);
        // Large braking: generator at its effective limit −33 666.7 W, friction the rest.
        let s = pt.split_coopt(0.0, -100_000.0);
        assert!((s.p_mg + 33_666.666_666_7).abs() < 1e-6);
        assert!((s.p_fbk + 66_333.333_333_3).abs() < 1e-6);
        assert!((s.p_b + 30_000.0).abs() < 1e-6);
        // Positive P_cb drives the motor, capped at 26 730 W; the engine adds on top.
        let s = pt.split_coopt(40_000.0, 20_000.0);
        assert_eq!(
            (s.p_d, s.p_eng, s.p_mg, s.p_fbk),
            (60_000.0, 40_000.0, 20_000.0, 0.0)
        );
        let s = pt.split_coopt(1e9, 1e9);
        assert_eq!((s.p_eng, s.p_mg), (73_000.0, 26_730.0));
    }

    #[test]
    fn blended_cd_keeps_engine_off_when_battery_suffices() {
        let pt = pt();
        for &p in &[-150_000.0, -20_000.0, 0.0, 300.0, 13_067.0, 26_730.0] {
            let s = pt.split_blended_cd(p);
            assert_eq!(s.p_eng, 0.0, "P_d {p}");
            assert_eq!(s.p_d, p);
        }
        // Just above P_mg,max the engine takes the whole demand.
        let s = pt.split_blended_cd(30_000.0);
        assert_eq!((s.p_eng, s.p_mg), (30_000.0, 0.0));
        // Beyond P_eng,max the motor makes up the rest.
        let s = pt.split_blended_cd(90_000.0);
        assert_eq!((s.p_eng, s.p_mg), (73_000.0, 17_000.0));
        // Out of range demands are clipped to [−183 666.7, 99 730].
        assert!((pt.split_blended_cd(1e9).p_d - 99_730.0).abs() < 1e-9);
        assert!((pt.split_blended_cd(-1e9).p_fbk + 150_000.0).abs() < 1e-6);
    }

    #[test]
    fn action_map_endpoints_and_nan() {
        assert_eq!(action_to_range(-1.0, -4.5, 2.6), -4.5);
        assert!((action_to_range(1.0, -4.5, 2.6) - 2.6).abs() < 1e-12);
        assert!((action_to_range(0.0, -4.5, 2.6) + 0.95).abs() < 1e-12);
        assert_eq!(action_to_range(7.0, 0.0, 10.0), 10.0);
        assert_eq!(action_to_range(f32::NAN, 0.0, 10.0), 0.0);
        assert_eq!(range_to_action(-100.0, -4.5, 2.6), -1.0);
        assert!((range_to_action(-0.95, -4.5, 2.6)).abs() < 1e-6);
    }

    /// `phev.limits = false`: the demand is achieved (the engine or the
    /// brake above their caps), the step still says it would have saturated,
    /// and a demand inside the limits is split exactly as with the limits.
    #[test]
    fn lifted_limits_achieve_the_demand_and_flag_it() {
        let mut p = crate::config::Phev::default();
        let limited = Powertrain::new(&p, 0.1).unwrap();
        p.limits = false;
        let free = Powertrain::new(&p, 0.1).unwrap();
        for (a_d, v) in [(2.6, 25.0), (2.6, 30.0), (-4.5, 29.0), (-4.5, 33.0)] {
            let (l, f) = (
                limited.step_demand(Demand::Accel(a_d), v, 0.5),
                free.step_demand(Demand::Accel(a_d), v, 0.5),
            );
            assert!(l.saturated && f.saturated, "{a_d} at {v}");
            assert!((f.accel - a_d).abs() < 1e-9, "{a_d} at {v}: {}", f.accel);
            assert!(
                (l.accel - a_d).abs() > 0.05,
                "limited {a_d} at {v}: {}",
                l.accel
            );
            let s = f.split;
            assert_eq!(s.p_d, s.p_eng + s.p_mg + s.p_fbk);
            assert!(s.p_eng > p.p_eng_max || s.p_fbk < p.p_brk_min, "{s:?}");
            assert!(s.p_mg == free.p_mg_max() || s.p_mg == free.p_mg_min());
        }
        for (a_d, v) in [(0.5, 20.0), (-1.0, 25.0), (0.0, 29.0)] {
            let (l, f) = (
                limited.step_demand(Demand::Accel(a_d), v, 0.5),
                free.step_demand(Demand::Accel(a_d), v, 0.5),
            );
            assert_eq!(l, f, "{a_d} at {v}");
        }
    }

    #[test]
    fn seq_accel_saturates_at_full_accel_25() {
        // (1587.6·2.6 + 345.33)·25/0.96 = 116 487 W > 99 730 W.
        let pt = pt();
        let st = pt.step(Approach::SeqAccel, &[1.0], 25.0, 0.6);
        assert!(st.saturated);
        assert!((st.accel_demand - 2.6).abs() < 1e-12);
        assert!((st.accel - 2.19470).abs() < 1e-4, "{}", st.accel);
        let st = pt.step_demand(Demand::Accel(0.5), 25.0, 0.6);
        assert!(!st.saturated && (st.accel - 0.5).abs() < 1e-9);
    }

    #[test]
    fn only_accel_and_out_of_range_power_saturate() {
        let pt = pt();
        for x in [-1.0f32, 0.0, 1.0] {
            assert!(!pt.step(Approach::CoOpt, &[x, x], 30.0, 0.5).saturated);
            assert!(!pt.step(Approach::SeqPower, &[x], 30.0, 0.5).saturated);
        }
        assert!(pt.step_demand(Demand::Power(2e5), 30.0, 0.5).saturated);
        assert!(!pt.step_demand(Demand::Power(5e4), 30.0, 0.5).saturated);
        assert!(pt
            .step(Approach::SeqPower, &[0.0], 30.0, 0.5)
            .accel_demand
            .is_nan());
    }

    #[test]
    fn batch_equals_scalar() {
        let pt = pt();
        let n = 37;
        for ap in Approach::ALL {
            let k = ap.act_dim();
            let actions: Vec<f32> = (0..n * k)
                .map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0)
                .collect();
            let v: Vec<f64> = (0..n).map(|i| i as f64).collect();
            let soc: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
            let mut out = vec![PowerStep::default(); n];
            pt.step_batch(ap, &actions, &v, &soc, &mut out);
            for i in 0..n {
                let want = pt.step(ap, &actions[i * k..(i + 1) * k], v[i], soc[i]);
                assert_eq!(
                    crate::vehicle::coopt_x4::tests::bits(&out[i]),
                    crate::vehicle::coopt_x4::tests::bits(&want),
                    "{ap} row {i}"
                );
            }
        }
    }
}
