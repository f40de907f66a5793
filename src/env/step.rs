//! One merge step of a block of environments (docs/MODEL.md §1, §4–§6): for each
//! environment in turn, the action through the powertrain (Eqns. 1–8) and
//! the merging vehicle's Euler kinematics; one traffic step with the merging
//! vehicle as an extra leader (docs/MODEL.md §2); neighbours, termination (collision >
//! stop > success, then truncation), the reward terms (docs/MODEL.md §6), episode
//! statistics and the observation (docs/MODEL.md §5); after an episode ends, the true
//! final observation is kept, the inter-episode traffic buffer runs and the
//! next episode starts (gym-style auto-reset).
//!
//! The step is generic over a [`Timer`] (`super::phases`): the ordinary step
//! uses the no-op one; `bench env --phases` charges each phase's time.

use super::batch::EnvParams;
use super::block::{EnvBlock, Out};
use super::observation::{obs_row, put_obs};
use super::phases::{NoTimer, Phase, TickTimer, Timer};
use super::reward::{step_reward, EnergyInput, Outcome};
use super::stats::StepInfo;
use crate::traffic::ExtraLeader;

impl EnvBlock {
    /// One merge step of every environment of the block, compiled for AVX2
    /// (and AVX-512) where the CPU has it (run-time dispatch; Rust never
    /// contracts to FMA, so every path gives bit-identical results); with
    /// phase timing on, the same step with a clock at every phase boundary.
    pub(super) fn step(&mut self, p: &EnvParams, actions: &[f32], out: Out<'_>) {
        match self.phase_ticks {
            None => self.step_with(p, actions, out, &mut NoTimer),
            Some(acc) => {
                let mut t = TickTimer::default();
                self.step_with(p, actions, out, &mut t);
                self.phase_ticks = Some(std::array::from_fn(|k| acc[k] + t.ticks[k]));
            }
        }
    }

    #[inline(always)]
    fn step_with<T: Timer>(&mut self, p: &EnvParams, actions: &[f32], out: Out<'_>, timer: &mut T) {
        #[cfg(target_arch = "x86_64")]
        if p.road.avx512 {
            // SAFETY: `road.avx512` implies the CPU has AVX2, FMA and
            // AVX-512 F and VL (`Road::new`, `BatchEnv::set_avx512`).
            unsafe { self.step_avx512(p, actions, out, timer) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if p.road.simd {
            // SAFETY: `road.simd` implies the CPU has AVX2 and FMA (`cpu_has_avx2_fma`).
            unsafe { self.step_avx2(p, actions, out, timer) };
            return;
        }
        self.step_generic(p, actions, out, timer)
    }

    /// The AVX2 step compiled with AVX-512 too, so that the eight-wide lane
    /// pass (`traffic::kernel512`) inlines into it (same results).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    unsafe fn step_avx512<T: Timer>(
        &mut self,
        p: &EnvParams,
        actions: &[f32],
        out: Out<'_>,
        timer: &mut T,
    ) {
        self.step_generic(p, actions, out, timer)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn step_avx2<T: Timer>(
        &mut self,
        p: &EnvParams,
        actions: &[f32],
        out: Out<'_>,
        timer: &mut T,
    ) {
        self.step_generic(p, actions, out, timer)
    }

    #[inline(always)]
    fn step_generic<T: Timer>(
        &mut self,
        p: &EnvParams,
        actions: &[f32],
        out: Out<'_>,
        timer: &mut T,
    ) {
        self.done.clear();
        let od = p.obs_dim;
        timer.start();
        // The powertrain of the whole block first: it reads only the actions
        // and the merging vehicles' (v, SOC), and `step_batch` takes co-opt
        // rows four at a time (same bits as one by one).
        p.powertrain
            .step_batch(p.approach, actions, &self.v, &self.soc, &mut self.ps);
        for i in 0..self.len() {
            self.traffic.prefetch(i + 1);
            let (d, v) = (self.d[i], self.v[i]);
            let ps = self.ps[i];
            let v_new = (v + ps.accel * p.dt).max(0.0);
            let a_new = (v_new - v) / p.dt;
            let d_new = d + v_new * p.dt;
            let jerk = (a_new - self.a[i]) / p.dt;
            let extra = p.layout.interacts(d).then_some(ExtraLeader { d, v });
            timer.lap(Phase::Powertrain);
            self.traffic
                .step_env_random(&p.road, i, &mut self.rng[i], extra);
            timer.lap(Phase::Traffic);
            let nb = self.neighbours(p, i, d_new);
            let (s_p1, s_f1) = nb.gaps(d_new, p.layout.length);
            let s_c = p.reward.collision_gap;
            let collided = p.layout.interacts(d_new)
                && ((nb.p1.id.is_some() && s_p1 < s_c) || (nb.f1.id.is_some() && s_f1 < s_c));
            let acc = &mut self.acc[i];
            let outcome = if collided {
                Outcome::Collision
            } else if v_new <= 0.0 {
                Outcome::Stop
            } else if d_new >= p.layout.success_d {
                Outcome::Success
            } else if acc.steps + 1 >= p.max_steps {
                Outcome::Truncated
            } else {
                Outcome::Running
            };
            if !acc.reached_merge && d_new >= 0.0 {
                acc.reached_merge = true;
                let l = self.traffic.lane(i);
                let find = |id: Option<u32>| {
                    id.and_then(|id| l.id.iter().position(|&x| x == id))
                        .map(|k| l.d[k])
                };
                // A vehicle no longer on the road left at the far end: it is ahead.
                acc.merge_behind =
                    self.init_f1[i].is_some() && find(self.init_f1[i]).is_none_or(|df| df > d_new);
                acc.merge_ahead_p1 = find(self.init_p1[i]).is_some_and(|dp| dp < d_new);
            }
            let energy = EnergyInput {
                cost: ps.cost(),
                p_d: ps.split.p_d,
                a_d: ps.accel_demand,
            };
            let terms = step_reward(&p.reward, d_new, v_new, &nb, jerk, energy, outcome);
            let saturated = ps.saturated.then(|| {
                let (lo, hi) = p.powertrain.p_d_range();
                let limited = p.powertrain.accel(v, ps.split.p_d.clamp(lo, hi));
                (ps.accel_demand, limited)
            });
            acc.add(&terms, ps.cost_fuel, ps.cost_elec, jerk, saturated);
            self.terms[i] = terms;
            out.reward[i] = terms.total() as f32;
            self.d[i] = d_new;
            self.v[i] = v_new;
            self.a[i] = a_new;
            self.soc[i] = ps.soc_new;
            if let Some(info) = &mut self.info {
                info[i] = StepInfo {
                    step: acc.steps,
                    d: d_new,
                    v: v_new,
                    a: a_new,
                    jerk,
                    p_d: ps.split.p_d,
                    p_eng: ps.split.p_eng,
                    p_mg: ps.split.p_mg,
                    p_fbk: ps.split.p_fbk,
                    p_b: ps.split.p_b,
                    soc: ps.soc_new,
                    cost_fuel: ps.cost_fuel,
                    cost_elec: ps.cost_elec,
                    saturated: ps.saturated,
                    a_demand: ps.accel_demand,
                    neighbours: [nb.p2, nb.p1, nb.f1, nb.f2].map(|n| (n.d, n.v)),
                    terms,
                    outcome: (outcome != Outcome::Running).then_some(outcome),
                };
            }
            let row = i * od..(i + 1) * od;
            let obs = obs_row(&nb, d_new, v_new, a_new, ps.soc_new);
            put_obs(&obs, &mut out.final_obs[row.clone()]);
            out.terminated[i] = matches!(
                outcome,
                Outcome::Collision | Outcome::Stop | Outcome::Success
            ) as u8;
            out.truncated[i] = (outcome == Outcome::Truncated) as u8;
            if outcome == Outcome::Running {
                put_obs(&obs, &mut out.obs[row]);
                timer.lap(Phase::Observe);
            } else {
                self.done
                    .push(self.acc[i].finish(self.first_env + i, outcome, ps.soc_new));
                timer.lap(Phase::Observe);
                if p.buffer_steps > 0 {
                    let t0 = std::time::Instant::now();
                    self.traffic
                        .run_quiet(&p.road, i, &mut self.rng[i], p.buffer_steps);
                    self.buffer_time += t0.elapsed();
                    timer.lap(Phase::Buffer);
                }
                self.reset_env(p, i, &mut out.obs[row]);
                timer.lap(Phase::Reset);
            }
        }
    }
}
