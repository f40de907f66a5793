//! Lossless snapshots of a [`BatchEnv`] (`VecEnv::save_state` /
//! `load_state`), for bit-identical resume of training.
//!
//! A snapshot ([`crate::snapshot`] fields) holds the shape (number of
//! environments, block size, approach, observation and action widths), then
//! per block: the traffic columns with padding, ids, counts, creation
//! counters and queues (`TrafficBlock::save_state`), the environments'
//! xoshiro streams, the merging vehicles' d, v, a, SOC, the initial f1 / p1
//! ids, the episode accumulators, the last step's reward terms and finished
//! episodes; finally the output rows (obs, final_obs, reward, terminated,
//! truncated). Not saved: the constants (rebuilt from the config) and the
//! trace recording switch (`record_info`), which do not change what a step
//! computes. A snapshot loads only into an environment of the same shape;
//! the config itself is not compared, so loading a state into an environment
//! built from different constants gives a valid but different continuation.

use super::batch::BatchEnv;
use super::block::EnvBlock;
use super::reward::TERM_WORDS;
use super::stats::{
    EpisodeAcc, EpisodeStats, ACC_WORDS, ACC_WORDS_V1, STATS_WORDS, STATS_WORDS_V1,
};
use super::Terms;
use crate::error::Result;
use crate::snapshot::{Reader, Writer};

/// Format tag of [`BatchEnv`] snapshots.
pub const FORMAT: &str = "batchsim-batch-env-2";
/// Format tag of snapshots whose episode accumulators and finished episodes
/// have no saturated-step accelerations (read, with those sums 0).
pub const FORMAT_V1: &str = "batchsim-batch-env-1";
/// Word of an absent vehicle id (ids are u32).
const NONE: u64 = u64::MAX;

fn ids_to_words(ids: &[Option<u32>]) -> Vec<u64> {
    ids.iter().map(|i| i.map_or(NONE, u64::from)).collect()
}

fn ids_from_words(r: &Reader<'_>, w: &[u64], out: &mut [Option<u32>]) -> Result<()> {
    for (o, &x) in out.iter_mut().zip(w) {
        *o = match x {
            NONE => None,
            x => Some(u32::try_from(x).map_err(|_| r.error(format!("vehicle id {x}")))?),
        };
    }
    Ok(())
}

impl EnvBlock {
    fn save_state(&self, w: &mut Writer<Vec<u8>>) {
        self.traffic.save_state(w);
        w.rngs("rng", &self.rng);
        w.f64s("d", &self.d);
        w.f64s("v", &self.v);
        w.f64s("a", &self.a);
        w.f64s("soc", &self.soc);
        w.u64s("init_f1", &ids_to_words(&self.init_f1));
        w.u64s("init_p1", &ids_to_words(&self.init_p1));
        let acc: Vec<u64> = self.acc.iter().flat_map(EpisodeAcc::to_words).collect();
        w.u64s("acc", &acc);
        let terms: Vec<u64> = self.terms.iter().flat_map(Terms::to_words).collect();
        w.u64s("terms", &terms);
        let done: Vec<u64> = self.done.iter().flat_map(EpisodeStats::to_words).collect();
        w.u64s("done", &done);
    }

    fn load_state(&mut self, r: &mut Reader<'_>, v1: bool) -> Result<()> {
        let k = self.len();
        let (acc_words, stats_words) = match v1 {
            true => (ACC_WORDS_V1, STATS_WORDS_V1),
            false => (ACC_WORDS, STATS_WORDS),
        };
        self.traffic.load_state(r)?;
        r.rngs_into("rng", &mut self.rng)?;
        r.f64s_into("d", &mut self.d)?;
        r.f64s_into("v", &mut self.v)?;
        r.f64s_into("a", &mut self.a)?;
        r.f64s_into("soc", &mut self.soc)?;
        let mut ids = vec![0u64; k];
        r.u64s_into("init_f1", &mut ids)?;
        ids_from_words(r, &ids, &mut self.init_f1)?;
        r.u64s_into("init_p1", &mut ids)?;
        ids_from_words(r, &ids, &mut self.init_p1)?;
        let mut acc = vec![0u64; k * acc_words];
        r.u64s_into("acc", &mut acc)?;
        for (a, w) in self.acc.iter_mut().zip(acc.chunks_exact(acc_words)) {
            *a = EpisodeAcc::from_words(w).ok_or_else(|| r.error("corrupt field `acc`"))?;
        }
        let mut terms = vec![0u64; k * TERM_WORDS];
        r.u64s_into("terms", &mut terms)?;
        for (t, w) in self.terms.iter_mut().zip(terms.chunks_exact(TERM_WORDS)) {
            *t = Terms::from_words(std::array::from_fn(|j| w[j]));
        }
        let done = r.u64s("done", k * stats_words)?;
        if !done.len().is_multiple_of(stats_words) {
            return Err(r.error("corrupt field `done`"));
        }
        self.done.clear();
        for w in done.chunks_exact(stats_words) {
            let s = EpisodeStats::from_words(w).ok_or_else(|| r.error("corrupt field `done`"))?;
            self.done.push(s);
        }
        Ok(())
    }
}

impl BatchEnv {
    /// The whole dynamic state as a snapshot (see the module header).
    pub fn snapshot(&self) -> Vec<u8> {
        let p = &self.params;
        let mut w = Writer::bytes();
        w.str("format", FORMAT);
        w.u64("envs", self.n as u64);
        w.u64("block_size", self.block_size as u64);
        w.str("approach", p.approach.name());
        w.u64("obs_dim", p.obs_dim as u64);
        w.u64("act_dim", p.act_dim as u64);
        for b in &self.blocks {
            b.save_state(&mut w);
        }
        w.f32s("obs", &self.obs);
        w.f32s("final_obs", &self.final_obs);
        w.f32s("reward", &self.reward);
        w.u8s("terminated", &self.terminated);
        w.u8s("truncated", &self.truncated);
        w.into_bytes()
    }

    /// Restore a [`snapshot`](Self::snapshot) of an environment of the same
    /// shape; on any mismatch or corruption `self` is left unchanged.
    pub fn restore(&mut self, bytes: &[u8]) -> Result<()> {
        let mut r = Reader::new(bytes, "env state");
        let v1 = {
            let mut probe = Reader::new(bytes, "env state");
            probe.expect_str("format", FORMAT_V1).is_ok()
        };
        r.expect_str("format", if v1 { FORMAT_V1 } else { FORMAT })?;
        r.expect("envs", self.n as u64, "number of environments")?;
        r.expect("block_size", self.block_size as u64, "block size")?;
        r.expect_str("approach", self.params.approach.name())?;
        r.expect("obs_dim", self.params.obs_dim as u64, "observation width")?;
        r.expect("act_dim", self.params.act_dim as u64, "action width")?;
        let mut e = self.clone();
        for b in &mut e.blocks {
            b.load_state(&mut r, v1)?;
        }
        r.f32s_into("obs", &mut e.obs)?;
        r.f32s_into("final_obs", &mut e.final_obs)?;
        r.f32s_into("reward", &mut e.reward)?;
        r.u8s_into("terminated", &mut e.terminated)?;
        r.u8s_into("truncated", &mut e.truncated)?;
        r.finish()?;
        *self = e;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{purpose_stream, uniform_in};
    use crate::vecenv::VecEnv;
    use crate::Config;

    fn cfg() -> Config {
        let mut c = Config::default();
        c.traffic.warmup_s = 20.0;
        c
    }

    fn random_actions(g: &mut crate::rng::Xoshiro256PlusPlus, out: &mut [f32]) {
        out.iter_mut()
            .for_each(|a| *a = uniform_in(g, -1.0, 1.0) as f32);
    }

    fn bits(x: &[f32]) -> Vec<u32> {
        x.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn loaded_env_steps_bit_identically() {
        let c = cfg();
        // 7 environments in blocks of 3: two full blocks and a partial one.
        let mut a = BatchEnv::with_block_size(&c, 7, 11, 3).unwrap();
        let mut g = purpose_stream(5, 1);
        let mut act = vec![0f32; 7 * a.act_dim()];
        for _ in 0..150 {
            random_actions(&mut g, &mut act);
            a.step(&act);
        }
        // A different seed: everything must come from the snapshot.
        let mut b = BatchEnv::with_block_size(&c, 7, 99, 3).unwrap();
        b.load_state(&a.save_state()).unwrap();
        assert_eq!(bits(a.observations()), bits(b.observations()));
        let (mut la, mut lb, mut stats) = (vec![], vec![], 0);
        for _ in 0..600 {
            random_actions(&mut g, &mut act);
            a.step(&act);
            b.step(&act);
            assert_eq!(bits(a.observations()), bits(b.observations()));
            assert_eq!(bits(a.final_observations()), bits(b.final_observations()));
            assert_eq!(bits(a.rewards()), bits(b.rewards()));
            assert_eq!(a.terminated(), b.terminated());
            assert_eq!(a.truncated(), b.truncated());
            let (sa, sb): (Vec<_>, Vec<_>) = (a.finished().collect(), b.finished().collect());
            assert!(sa
                .iter()
                .zip(&sb)
                .all(|(x, y)| x.to_words() == y.to_words()));
            assert_eq!(sa.len(), sb.len());
            stats += sa.len();
            a.drain_episodes(&mut la);
            b.drain_episodes(&mut lb);
        }
        assert!(stats > 10, "only {stats} episodes ended");
        assert_eq!(la, lb);
        assert_eq!(a.save_state(), b.save_state());
    }

    #[test]
    fn refuses_other_shapes_and_corrupt_input_without_change() {
        let c = cfg();
        let a = BatchEnv::new(&c, 6, 1).unwrap();
        let saved = a.save_state();
        let mut b = BatchEnv::new(&c, 4, 2).unwrap();
        let before = b.save_state();
        let err = b.load_state(&saved).unwrap_err().to_string();
        assert!(
            err.contains("number of environments = 6")
                && err.contains("number of environments = 4"),
            "{err}"
        );
        let mut d = BatchEnv::with_block_size(&c, 6, 2, 4).unwrap();
        let err = d.load_state(&saved).unwrap_err().to_string();
        assert!(err.contains("block size"), "{err}");
        let mut s = c.clone();
        s.run.approach = crate::Approach::SeqPower;
        let err = BatchEnv::new(&s, 6, 2)
            .unwrap()
            .load_state(&saved)
            .unwrap_err()
            .to_string();
        assert!(err.contains("approach"), "{err}");
        let mut e = BatchEnv::new(&c, 6, 2).unwrap();
        let fresh = e.save_state();
        for cut in [10, saved.len() / 2, saved.len() - 1] {
            assert!(e.load_state(&saved[..cut]).is_err(), "cut at {cut}");
        }
        assert!(e.load_state(&[saved.as_slice(), &[0]].concat()).is_err());
        assert_eq!(e.save_state(), fresh, "a failed load changed the env");
        assert_eq!(b.save_state(), before);
    }
}
