//! One block of environments (docs/MODEL.md §4–§6): the traffic columns of
//! its environments, the merging vehicles' columns, their random streams and
//! episode accumulators, and what starts an episode (warm-up traffic, the
//! initial speed and SOC, the first observation). The step itself is
//! `super::step`; the batch of blocks `super::batch`.

use super::batch::EnvParams;
use super::observation::{neighbours_from, write_obs, Neighbours};
use super::phases::PHASES;
use super::reward::Terms;
use super::stats::{EpisodeAcc, EpisodeStats, StepInfo};
use crate::rng::{uniform_in, Xoshiro256PlusPlus};
use crate::traffic::scan::count_ahead;
use crate::traffic::TrafficBlock;
use crate::vehicle::PowerStep;

/// A block of environments: traffic columns plus merging-vehicle columns.
#[derive(Debug, Clone)]
pub struct EnvBlock {
    pub(super) first_env: usize,
    pub traffic: TrafficBlock,
    pub(super) rng: Vec<Xoshiro256PlusPlus>,
    /// Merging vehicle: position \[m], speed [m/s], last acceleration [m/s²], SOC.
    pub d: Vec<f64>,
    pub v: Vec<f64>,
    pub a: Vec<f64>,
    pub soc: Vec<f64>,
    pub(super) init_f1: Vec<Option<u32>>,
    pub(super) init_p1: Vec<Option<u32>>,
    pub(super) acc: Vec<EpisodeAcc>,
    /// Reward terms of the last step, per environment.
    pub terms: Vec<Terms>,
    pub(super) done: Vec<EpisodeStats>,
    pub(super) info: Option<Vec<StepInfo>>,
    /// Core time spent in inter-episode traffic buffers (two clock reads
    /// per episode; for `bench env`'s phase split, not part of the state).
    pub(super) buffer_time: std::time::Duration,
    /// Ticks per phase of the step (`super::phases`) while phase timing is
    /// on; not part of the state.
    pub(super) phase_ticks: Option<[u64; PHASES]>,
    /// The step's powertrain results, one per environment (scratch).
    pub(super) ps: Vec<PowerStep>,
}

/// Output rows of one block for one step.
pub(super) struct Out<'a> {
    pub(super) obs: &'a mut [f32],
    pub(super) final_obs: &'a mut [f32],
    pub(super) reward: &'a mut [f32],
    pub(super) terminated: &'a mut [u8],
    pub(super) truncated: &'a mut [u8],
}

impl Out<'_> {
    /// The same rows, borrowed for one more step.
    pub(super) fn reborrow(&mut self) -> Out<'_> {
        Out {
            obs: self.obs,
            final_obs: self.final_obs,
            reward: self.reward,
            terminated: self.terminated,
            truncated: self.truncated,
        }
    }
}

impl EnvBlock {
    pub(super) fn new(p: &EnvParams, first_env: usize, rng: Vec<Xoshiro256PlusPlus>) -> Self {
        let n = rng.len();
        Self {
            first_env,
            traffic: TrafficBlock::new(&p.road, n),
            rng,
            d: vec![0.0; n],
            v: vec![0.0; n],
            a: vec![0.0; n],
            soc: vec![0.0; n],
            init_f1: vec![None; n],
            init_p1: vec![None; n],
            acc: vec![EpisodeAcc::default(); n],
            terms: vec![Terms::default(); n],
            done: Vec::with_capacity(n),
            info: None,
            buffer_time: std::time::Duration::ZERO,
            phase_ticks: None,
            ps: vec![PowerStep::default(); n],
        }
    }

    pub(super) fn len(&self) -> usize {
        self.rng.len()
    }

    /// Warm-up traffic and the first episode of every environment.
    pub(super) fn start(&mut self, p: &EnvParams, obs: &mut [f32]) {
        #[cfg(target_arch = "x86_64")]
        if p.road.avx512 {
            // SAFETY: `road.avx512` implies the CPU has AVX2, FMA and AVX-512 F, VL.
            unsafe { self.start_avx512(p, obs) };
            return;
        }
        #[cfg(target_arch = "x86_64")]
        if p.road.simd {
            // SAFETY: `road.simd` implies the CPU has AVX2 and FMA (`cpu_has_avx2_fma`).
            unsafe { self.start_avx2(p, obs) };
            return;
        }
        self.start_generic(p, obs)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn start_avx2(&mut self, p: &EnvParams, obs: &mut [f32]) {
        self.start_generic(p, obs)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma,avx512f,avx512vl")]
    unsafe fn start_avx512(&mut self, p: &EnvParams, obs: &mut [f32]) {
        self.start_generic(p, obs)
    }

    #[inline(always)]
    fn start_generic(&mut self, p: &EnvParams, obs: &mut [f32]) {
        for i in 0..self.len() {
            self.traffic
                .run_quiet(&p.road, i, &mut self.rng[i], p.warmup_steps);
            self.reset_env(p, i, &mut obs[i * p.obs_dim..(i + 1) * p.obs_dim]);
        }
    }

    #[inline(always)]
    pub(super) fn neighbours(&self, p: &EnvParams, i: usize, d_m: f64) -> Neighbours {
        let l = self.traffic.lane(i);
        let k = count_ahead(p.road.isa(), self.traffic.d_window(i), l.d.len(), d_m);
        neighbours_from(&p.layout, d_m, k, l.d, l.v, l.a, l.id, p.speed_limit)
    }

    /// Start a new episode in environment `i` and write its first observation.
    pub(super) fn reset_env(&mut self, p: &EnvParams, i: usize, obs: &mut [f32]) {
        let rng = &mut self.rng[i];
        let v = uniform_in(rng, p.init_speed.0, p.init_speed.1);
        let soc = uniform_in(rng, p.init_soc.0, p.init_soc.1);
        let d = p.layout.start_d;
        self.d[i] = d;
        self.v[i] = v;
        self.a[i] = 0.0;
        self.soc[i] = soc;
        let nb = self.neighbours(p, i, d);
        self.init_f1[i] = nb.f1.id;
        self.init_p1[i] = nb.p1.id;
        self.acc[i] = EpisodeAcc {
            init_speed: v,
            init_soc: soc,
            ..Default::default()
        };
        write_obs(&nb, d, v, 0.0, soc, obs);
    }
}
