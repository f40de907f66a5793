//! The batched merge environment (docs/MODEL.md §1, §4–§6): N environments in
//! structure-of-arrays form, stepped together with one action row each.
//!
//! Environments are grouped in fixed blocks (`super::block`); a step runs the blocks in
//! parallel with rayon (each environment owns its traffic columns and its
//! xoshiro stream, so results are bit-identical for any thread count and any
//! block size). One merge step of one environment (`super::step`, which
//! `bench env --phases` can time phase by phase, `super::phases`):
//! 1. the action goes through the powertrain (`vehicle::Powertrain::step_batch`,
//!    for the whole block before the per-environment loop);
//!    v ← max(0, v + a·Δt), d ← d + v·Δt (the Euler rule of the traffic);
//! 2. one traffic step, with the merging vehicle's old state as a leader of
//!    the vehicle behind it while it is in the junction or on the main road;
//! 3. neighbours, termination (collision > stop > success), truncation at
//!    `run.episode_s`, reward terms, episode statistics;
//! 4. auto-reset: the true final observation is kept, traffic runs the
//!    `traffic.buffer_s` buffer without a merging vehicle, a new episode starts
//!    at `geometry.start_d` with a uniform speed and SOC.
//!
//! New environments first run `traffic.warmup_s` of traffic. The whole
//! dynamic state can be saved and restored losslessly (`super::state`).

use super::block::{EnvBlock, Out};
use super::geometry::Layout;
use super::phases::PHASES;
use super::reward::{Outcome, RewardParams, Terms};
use super::stats::{EpisodeAcc, EpisodeStats, StepInfo};
use crate::config::{Approach, Config};
use crate::error::{Error, Result};
use crate::rng::{env_streams, Xoshiro256PlusPlus};
use crate::traffic::{cpu_has_avx2_fma, cpu_has_avx512, Road, TrafficBlock};
use crate::vecenv::{EpisodeLog, VecEnv};
use crate::vehicle::{PowerStep, Powertrain};
use rayon::prelude::*;

/// Constants of every environment, derived once from the config.
#[derive(Debug, Clone)]
pub struct EnvParams {
    pub road: Road,
    pub layout: Layout,
    pub powertrain: Powertrain,
    pub reward: RewardParams,
    pub approach: Approach,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub dt: f64,
    pub max_steps: u32,
    pub buffer_steps: u32,
    pub warmup_steps: u32,
    pub speed_limit: f64,
    pub init_speed: (f64, f64),
    pub init_soc: (f64, f64),
}

impl EnvParams {
    pub fn new(cfg: &Config) -> Result<Self> {
        cfg.validate()?;
        let powertrain = Powertrain::from_config(cfg)?;
        let dt = cfg.run.dt;
        let steps = |s: f64| (s / dt).round() as u32;
        Ok(Self {
            road: Road::new(cfg),
            layout: Layout::new(&cfg.geometry),
            reward: RewardParams::new(cfg, powertrain.c_max()),
            powertrain,
            approach: cfg.run.approach,
            obs_dim: cfg.run.approach.obs_dim(),
            act_dim: cfg.run.approach.act_dim(),
            dt,
            max_steps: steps(cfg.run.episode_s).max(1),
            buffer_steps: steps(cfg.traffic.buffer_s),
            warmup_steps: steps(cfg.traffic.warmup_s),
            speed_limit: cfg.traffic.speed_limit,
            init_speed: (cfg.run.init_speed_min, cfg.run.init_speed_max),
            init_soc: (cfg.run.init_soc_min, cfg.run.init_soc_max),
        })
    }
}

/// N merge environments stepped together.
#[derive(Debug, Clone)]
pub struct BatchEnv {
    pub(super) params: EnvParams,
    pub(super) blocks: Vec<EnvBlock>,
    pub(super) block_size: usize,
    pub(super) n: usize,
    pub(super) obs: Vec<f32>,
    pub(super) final_obs: Vec<f32>,
    pub(super) reward: Vec<f32>,
    pub(super) terminated: Vec<u8>,
    pub(super) truncated: Vec<u8>,
}

/// Default number of environments per block.
pub const DEFAULT_BLOCK: usize = 32;

impl BatchEnv {
    /// `n` environments of `cfg` (approach `cfg.run.approach`), streams from `seed`.
    pub fn new(cfg: &Config, n: usize, seed: u64) -> Result<Self> {
        Self::with_block_size(cfg, n, seed, DEFAULT_BLOCK)
    }

    /// As [`BatchEnv::new`] with an explicit block size (results do not depend on it).
    pub fn with_block_size(cfg: &Config, n: usize, seed: u64, block_size: usize) -> Result<Self> {
        if n == 0 {
            return Err(Error::invalid("envs", 0, "≥ 1".into()));
        }
        Ok(Self::from_params(EnvParams::new(cfg)?, n, seed, block_size))
    }

    /// `n` ≥ 1 environments of `params` with streams from `seed`, traffic
    /// warmed up and first episodes started.
    fn from_params(params: EnvParams, n: usize, seed: u64, block_size: usize) -> Self {
        let block_size = block_size.clamp(1, n);
        let mut streams = env_streams(seed, n).into_iter();
        let blocks: Vec<EnvBlock> = (0..n.div_ceil(block_size))
            .map(|b| {
                let k = block_size.min(n - b * block_size);
                EnvBlock::new(&params, b * block_size, streams.by_ref().take(k).collect())
            })
            .collect();
        let od = params.obs_dim;
        let mut env = Self {
            params,
            blocks,
            block_size,
            n,
            obs: vec![0.0; n * od],
            final_obs: vec![0.0; n * od],
            reward: vec![0.0; n],
            terminated: vec![0; n],
            truncated: vec![0; n],
        };
        let p = &env.params;
        env.blocks
            .par_iter_mut()
            .zip(env.obs.par_chunks_mut(block_size * od))
            .for_each(|(b, obs)| b.start(p, obs));
        env.final_obs.copy_from_slice(&env.obs);
        env
    }

    /// Start every environment afresh as [`BatchEnv::new`] with `seed`
    /// would (same constants and builds, same number of environments and
    /// block size; per-step info recording and phase timing stay as they
    /// were), writing into the same output columns: `observations()` and
    /// the other columns keep their addresses (the Python package hands
    /// them out as numpy views).
    pub fn reseed(&mut self, seed: u64) {
        let recording = self.blocks[0].info.is_some();
        let timing = self.blocks[0].phase_ticks.is_some();
        let fresh = Self::from_params(self.params.clone(), self.n, seed, self.block_size);
        self.blocks = fresh.blocks;
        self.obs.copy_from_slice(&fresh.obs);
        self.final_obs.copy_from_slice(&fresh.final_obs);
        self.reward.copy_from_slice(&fresh.reward);
        self.terminated.copy_from_slice(&fresh.terminated);
        self.truncated.copy_from_slice(&fresh.truncated);
        self.record_info(recording);
        self.set_phase_timing(timing);
    }

    /// Bytes [`BatchEnv::new`] allocates at its peak for `n` environments
    /// of `cfg`, from the columns' own sizes (≈ 7.3 KB per environment at
    /// the defaults, most of it the traffic columns of
    /// `traffic.max_vehicles` slots; tested against a measured allocation,
    /// `tests/mem.rs`). A clone takes the same less the streams' list.
    pub fn bytes_for(cfg: &Config, n: usize) -> u64 {
        use std::mem::size_of;
        let od = cfg.run.approach.obs_dim();
        // Per environment: its stream (and the list the streams are drawn
        // into while the blocks are built), merging vehicle d, v, a, SOC,
        // initial f1 / p1, accumulator, reward terms, a finished episode,
        // the powertrain's result; then the output rows.
        let block = 2 * size_of::<Xoshiro256PlusPlus>()
            + 4 * size_of::<f64>()
            + 2 * size_of::<Option<u32>>()
            + size_of::<EpisodeAcc>()
            + size_of::<Terms>()
            + size_of::<EpisodeStats>()
            + size_of::<PowerStep>();
        let out = 2 * od * size_of::<f32>() + size_of::<f32>() + 2;
        let blocks =
            (n.div_ceil(DEFAULT_BLOCK) as u64).saturating_mul(size_of::<EnvBlock>() as u64);
        TrafficBlock::bytes_for(cfg.traffic.max_vehicles, cfg.traffic.max_queue, n)
            .saturating_add((n as u64).saturating_mul((block + out) as u64))
            .saturating_add(blocks)
    }

    /// The environment constants.
    pub fn params(&self) -> &EnvParams {
        &self.params
    }

    /// Choose the AVX2 or the portable build of the step (same results);
    /// AVX2 is used only where the CPU has it.
    pub fn set_simd(&mut self, on: bool) {
        self.params.road.simd = on && cpu_has_avx2_fma();
        self.params.road.avx512 &= self.params.road.simd;
    }

    /// With the AVX2 build, choose whether the lanes' follower pass runs
    /// eight-wide with AVX-512 (same results); used only where the CPU has it.
    pub fn set_avx512(&mut self, on: bool) {
        self.params.road.avx512 = on && self.params.road.simd && cpu_has_avx512();
    }

    /// Number of environments per block.
    pub fn block_size(&self) -> usize {
        self.block_size
    }

    /// Record a [`StepInfo`] per environment at every step (for traces).
    pub fn record_info(&mut self, on: bool) {
        for b in &mut self.blocks {
            b.info = on.then(|| vec![StepInfo::default(); b.len()]);
        }
    }

    /// The last step's info of environment `e` (when recording).
    pub fn info(&self, e: usize) -> Option<&StepInfo> {
        let b = &self.blocks[e / self.block_size];
        b.info.as_ref().map(|v| &v[e % self.block_size])
    }

    /// Reward terms of the last step of environment `e`.
    pub fn terms(&self, e: usize) -> Terms {
        self.blocks[e / self.block_size].terms[e % self.block_size]
    }

    /// Merging vehicle (d, v, a, soc) and main-road vehicle count of environment `e`.
    pub fn merging_state(&self, e: usize) -> (f64, f64, f64, f64, usize) {
        let b = &self.blocks[e / self.block_size];
        let i = e % self.block_size;
        (b.d[i], b.v[i], b.a[i], b.soc[i], b.traffic.count(i))
    }

    /// Check an action batch (shape and finiteness) before stepping.
    pub fn check_actions(&self, actions: &[f32]) -> Result<()> {
        let want = self.n * self.params.act_dim;
        if actions.len() != want {
            return Err(Error::Input(format!(
                "actions: expected {} envs × {} = {want} values, got {}",
                self.n,
                self.params.act_dim,
                actions.len()
            )));
        }
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(Error::Input(format!(
                "actions: non-finite value {} for env {} (index {k})",
                actions[k],
                k / self.params.act_dim
            )));
        }
        Ok(())
    }

    /// Validate, then step.
    pub fn step_checked(&mut self, actions: &[f32]) -> Result<()> {
        self.check_actions(actions)?;
        self.step_unchecked(actions);
        Ok(())
    }

    /// Step every environment (actions already validated).
    pub fn step_unchecked(&mut self, actions: &[f32]) {
        let chunk = self.block_size * self.params.act_dim;
        let (p, blocks) = self.par_blocks();
        blocks
            .zip(actions.par_chunks(chunk))
            .for_each(|((b, out), act)| b.step(p, act, out));
    }

    /// The constants and, in parallel, every block with its rows of the
    /// output columns: what each task of a step (`step_unchecked`) and of a
    /// rollout (`super::rollout`) works on.
    pub(super) fn par_blocks(
        &mut self,
    ) -> (
        &EnvParams,
        impl IndexedParallelIterator<Item = (&mut EnvBlock, Out<'_>)>,
    ) {
        let p = &self.params;
        let (bs, od) = (self.block_size, p.obs_dim);
        let blocks = (
            self.blocks.par_iter_mut(),
            self.obs.par_chunks_mut(bs * od),
            self.final_obs.par_chunks_mut(bs * od),
            self.reward.par_chunks_mut(bs),
            self.terminated.par_chunks_mut(bs),
            self.truncated.par_chunks_mut(bs),
        )
            .into_par_iter()
            .map(|(b, obs, final_obs, reward, terminated, truncated)| {
                let out = Out {
                    obs,
                    final_obs,
                    reward,
                    terminated,
                    truncated,
                };
                (b, out)
            });
        (p, blocks)
    }

    /// Core time (summed over threads) spent so far in the traffic buffers
    /// between episodes.
    pub fn buffer_time(&self) -> std::time::Duration {
        self.blocks.iter().map(|b| b.buffer_time).sum()
    }

    /// Charge each phase of the step to its own clock from now on (`true`,
    /// counters reset) or stop timing (`false`): `bench env --phases`.
    /// Results are the same either way; timed steps run slower.
    pub fn set_phase_timing(&mut self, on: bool) {
        for b in &mut self.blocks {
            b.phase_ticks = on.then_some([0; PHASES]);
        }
    }

    /// Ticks per phase (`super::phases::PHASE_NAMES` order), summed over
    /// blocks, since phase timing was switched on (zeros when off).
    pub fn phase_ticks(&self) -> [u64; PHASES] {
        let mut t = [0; PHASES];
        for b in &self.blocks {
            for (acc, x) in t.iter_mut().zip(b.phase_ticks.unwrap_or_default()) {
                *acc += x;
            }
        }
        t
    }

    /// Episodes that ended in the last step, in environment order.
    pub fn finished(&self) -> impl Iterator<Item = &EpisodeStats> {
        self.blocks.iter().flat_map(|b| b.done.iter())
    }
}

impl VecEnv for BatchEnv {
    fn num_envs(&self) -> usize {
        self.n
    }
    fn obs_dim(&self) -> usize {
        self.params.obs_dim
    }
    fn act_dim(&self) -> usize {
        self.params.act_dim
    }
    fn observations(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, actions: &[f32]) {
        self.step_unchecked(actions)
    }
    fn rewards(&self) -> &[f32] {
        &self.reward
    }
    fn terminated(&self) -> &[u8] {
        &self.terminated
    }
    fn truncated(&self) -> &[u8] {
        &self.truncated
    }
    fn final_observations(&self) -> &[f32] {
        &self.final_obs
    }
    fn drain_episodes(&mut self, out: &mut Vec<EpisodeLog>) {
        out.extend(self.finished().map(|s| EpisodeLog {
            env: s.env,
            ret: s.ret,
            near_miss: s.terms.gap,
            len: s.steps,
            collision: s.outcome == Outcome::Collision,
            stop: s.outcome == Outcome::Stop,
            success: s.outcome == Outcome::Success,
            truncated: s.outcome == Outcome::Truncated,
        }));
    }
    fn save_state(&self) -> Vec<u8> {
        self.snapshot()
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.restore(bytes)
    }
}
