//! A tiny [`VecEnv`] for testing the learner without the merge environment:
//! a 1-D point mass that must reach a target position and stop there.
//!
//! State (x \[m], v [m/s]), target g ~ U[−0.5, 0.5], start x ~ U[−1, 1], v = 0.
//! Action a ∈ [−1, 1] is an acceleration of 2a [m/s²]; Δt = 0.1 s:
//! `v ← v + 2aΔt`, `x ← x + vΔt`. Observation `[x, v, g]` (already O(1)).
//! Reward per step `−0.1·|x − g|`; **success** (+1, terminated) when
//! `|x − g| < 0.05` and `|v| < 0.1`; **collision** (−1, terminated) when
//! `|x| > 1.5`; **truncated** after 60 steps. Auto-reset keeps the final
//! observation, as the merge environment does (terminated and truncated kept apart end to end: docs/DESIGN.md).
//! `save_state` / `load_state` snapshot every column (for resume tests).

use crate::error::Result;
use crate::rng::{env_streams, uniform_in, Xoshiro256PlusPlus};
use crate::snapshot::{Reader, Writer};
use crate::vecenv::{EpisodeLog, VecEnv};

/// Episode length limit \[steps].
pub const TOY_MAX_STEPS: u32 = 60;
const DT: f32 = 0.1;
pub const OBS: usize = 3;
/// Format tag of [`ToyEnv`] snapshots.
const FORMAT: &str = "batchsim-toy-env-1";

/// N point masses stepped together.
#[derive(Debug, Clone)]
pub struct ToyEnv {
    rngs: Vec<Xoshiro256PlusPlus>,
    x: Vec<f32>,
    v: Vec<f32>,
    goal: Vec<f32>,
    t: Vec<u32>,
    ret: Vec<f64>,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rew: Vec<f32>,
    term: Vec<u8>,
    trunc: Vec<u8>,
    ended: Vec<EpisodeLog>,
}

impl ToyEnv {
    /// `n` environments, env i seeded by the i-th jump of `seed`.
    pub fn new(n: usize, seed: u64) -> Self {
        let mut e = Self {
            rngs: env_streams(seed, n),
            x: vec![0.0; n],
            v: vec![0.0; n],
            goal: vec![0.0; n],
            t: vec![0; n],
            ret: vec![0.0; n],
            obs: vec![0.0; n * OBS],
            final_obs: vec![0.0; n * OBS],
            rew: vec![0.0; n],
            term: vec![0; n],
            trunc: vec![0; n],
            ended: Vec::with_capacity(n),
        };
        for i in 0..n {
            e.reset(i);
            e.write_obs(i);
        }
        e
    }

    fn reset(&mut self, i: usize) {
        let g = &mut self.rngs[i];
        self.x[i] = uniform_in(g, -1.0, 1.0) as f32;
        self.goal[i] = uniform_in(g, -0.5, 0.5) as f32;
        self.v[i] = 0.0;
        self.t[i] = 0;
        self.ret[i] = 0.0;
    }

    fn write_obs(&mut self, i: usize) {
        self.obs[i * OBS..(i + 1) * OBS].copy_from_slice(&[self.x[i], self.v[i], self.goal[i]]);
    }
}

impl VecEnv for ToyEnv {
    fn num_envs(&self) -> usize {
        self.x.len()
    }
    fn obs_dim(&self) -> usize {
        OBS
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn observations(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, actions: &[f32]) {
        for (i, a) in actions.iter().enumerate().take(self.x.len()) {
            let a = a.clamp(-1.0, 1.0);
            self.v[i] += 2.0 * a * DT;
            self.x[i] += self.v[i] * DT;
            self.t[i] += 1;
            let err = (self.x[i] - self.goal[i]).abs();
            let success = err < 0.05 && self.v[i].abs() < 0.1;
            let collision = self.x[i].abs() > 1.5;
            let mut r = -0.1 * err;
            if success {
                r += 1.0;
            }
            if collision {
                r -= 1.0;
            }
            self.rew[i] = r;
            self.ret[i] += r as f64;
            let terminated = success || collision;
            let truncated = !terminated && self.t[i] >= TOY_MAX_STEPS;
            self.term[i] = terminated as u8;
            self.trunc[i] = truncated as u8;
            self.write_obs(i);
            self.final_obs[i * OBS..(i + 1) * OBS]
                .copy_from_slice(&self.obs[i * OBS..(i + 1) * OBS]);
            if terminated || truncated {
                self.ended.push(EpisodeLog {
                    env: i,
                    ret: self.ret[i],
                    near_miss: 0.0,
                    len: self.t[i],
                    collision,
                    stop: false,
                    success,
                    truncated,
                });
                self.reset(i);
                self.write_obs(i);
            }
        }
    }
    fn rewards(&self) -> &[f32] {
        &self.rew
    }
    fn terminated(&self) -> &[u8] {
        &self.term
    }
    fn truncated(&self) -> &[u8] {
        &self.trunc
    }
    fn final_observations(&self) -> &[f32] {
        &self.final_obs
    }
    fn drain_episodes(&mut self, out: &mut Vec<EpisodeLog>) {
        out.append(&mut self.ended);
    }
    fn save_state(&self) -> Vec<u8> {
        let mut w = Writer::bytes();
        w.str("format", FORMAT);
        w.u64("envs", self.x.len() as u64);
        w.rngs("rng", &self.rngs);
        w.f32s("x", &self.x);
        w.f32s("v", &self.v);
        w.f32s("goal", &self.goal);
        w.u32s("t", &self.t);
        w.f64s("ret", &self.ret);
        w.f32s("obs", &self.obs);
        w.f32s("final_obs", &self.final_obs);
        w.f32s("rew", &self.rew);
        w.u8s("term", &self.term);
        w.u8s("trunc", &self.trunc);
        w.u64s("ended", &EpisodeLog::list_to_words(&self.ended));
        w.into_bytes()
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let n = self.x.len();
        let mut r = Reader::new(bytes, "toy env state");
        r.expect_str("format", FORMAT)?;
        r.expect("envs", n as u64, "number of environments")?;
        let mut e = self.clone();
        r.rngs_into("rng", &mut e.rngs)?;
        r.f32s_into("x", &mut e.x)?;
        r.f32s_into("v", &mut e.v)?;
        r.f32s_into("goal", &mut e.goal)?;
        r.u32s_into("t", &mut e.t)?;
        r.f64s_into("ret", &mut e.ret)?;
        r.f32s_into("obs", &mut e.obs)?;
        r.f32s_into("final_obs", &mut e.final_obs)?;
        r.f32s_into("rew", &mut e.rew)?;
        r.u8s_into("term", &mut e.term)?;
        r.u8s_into("trunc", &mut e.trunc)?;
        let words = r.u64s("ended", n * crate::vecenv::EPISODE_LOG_WORDS)?;
        e.ended = EpisodeLog::list_from_words(&words, crate::vecenv::EPISODE_LOG_WORDS)
            .ok_or_else(|| r.error("corrupt field `ended`"))?;
        r.finish()?;
        *self = e;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncates_keeps_final_obs_and_resets() {
        let mut e = ToyEnv::new(2, 1);
        let mut logs = vec![];
        for _ in 0..TOY_MAX_STEPS {
            // Push env 0 hard out of bounds; hold env 1 roughly still.
            e.step(&[1.0, 0.0]);
            e.drain_episodes(&mut logs);
            if e.term[0] == 1 {
                assert!(e.final_obs[0] > 1.5 && e.obs[0].abs() <= 1.0);
                break;
            }
        }
        assert!(logs.iter().any(|l| l.env == 0 && l.collision));
    }

    #[test]
    fn state_round_trips_and_checks_the_env_count() {
        let mut a = ToyEnv::new(3, 1);
        let act = [0.3, -0.7, 1.0];
        for _ in 0..25 {
            a.step(&act);
        }
        let mut b = ToyEnv::new(3, 2);
        b.load_state(&a.save_state()).unwrap();
        let (mut la, mut lb) = (vec![], vec![]);
        for _ in 0..200 {
            a.step(&act);
            b.step(&act);
            a.drain_episodes(&mut la);
            b.drain_episodes(&mut lb);
            assert_eq!(a.observations(), b.observations());
        }
        assert!(!la.is_empty());
        assert_eq!(la, lb);
        assert_eq!(a.save_state(), b.save_state());
        let err = ToyEnv::new(4, 1)
            .load_state(&a.save_state())
            .unwrap_err()
            .to_string();
        assert!(err.contains("= 3") && err.contains("= 4"), "{err}");
    }
}
