//! Built-in policies that need no learner, so the environment can be run,
//! benchmarked and evaluated on its own (issue 3):
//!
//! * `constant:A` — a constant acceleration demand A [m/s²];
//! * `random` — uniform actions in [−1, 1] from a seeded stream;
//! * `idm` — a rule-based merging controller: follow the vehicle ahead (or
//!   its projection) with the IDM at the speed limit, and accept the gap
//!   ahead of the nearest follower only when it is large enough; otherwise
//!   yield and merge behind it.
//!
//! Acceleration demands become actions of any approach through the
//! powertrain's inverse dynamics (`Powertrain::action_for_accel`); co-opt
//! rows go four at a time (`Powertrain::coopt_actions_for_accel_x4`, the
//! same values).

use crate::config::Config;
use crate::env::observation::ObsView;
use crate::error::{Error, Result};
use crate::rng::{uniform_in, Xoshiro256PlusPlus};
use crate::traffic::IdmConsts;
use crate::vehicle::Powertrain;
use crate::Approach;

/// Rows per parallel task of the stateless baselines.
pub const ROWS_PER_TASK: usize = 256;

/// The accepted policy names, for error messages.
pub const POLICY_NAMES: &str = "constant:A (A in m/s², e.g. constant:0), random, idm";

/// A rule-based or constant policy.
#[derive(Debug, Clone)]
pub enum Baseline {
    Constant(f64),
    Random(Xoshiro256PlusPlus),
    Idm(IdmMerge),
}

impl Baseline {
    /// Parse `constant:A`, `random` or `idm` (built for `cfg`'s network
    /// and traffic); `seed` drives `random`.
    pub fn parse(name: &str, cfg: &Config, seed: u64) -> Result<Self> {
        use crate::rng::SeedableRng;
        let bad = || Error::invalid("policy", name, POLICY_NAMES.to_string());
        match name {
            "random" => Ok(Baseline::Random(Xoshiro256PlusPlus::seed_from_u64(
                seed ^ crate::rng::tag::RANDOM_POLICY,
            ))),
            "idm" => Ok(Baseline::Idm(IdmMerge::new(cfg))),
            _ => {
                let a = name.strip_prefix("constant:").ok_or_else(bad)?;
                let a: f64 = a.trim().parse().map_err(|_| bad())?;
                if !a.is_finite() {
                    return Err(bad());
                }
                Ok(Baseline::Constant(a))
            }
        }
    }

    /// Actions for a batch of observation rows (`obs`: n × obs_dim).
    ///
    /// `constant` and `idm` act on each row alone ([`RowPolicy`]), so they
    /// run in parallel over chunks of [`ROWS_PER_TASK`] rows (the same values
    /// for any thread count); `random` draws from its one stream in row order.
    pub fn act(&mut self, pt: &Powertrain, approach: Approach, obs: &[f32], out: &mut [f32]) {
        match self {
            Baseline::Random(rng) => out
                .iter_mut()
                .for_each(|x| *x = uniform_in(rng, -1.0, 1.0) as f32),
            _ => {
                let rp = self.row_wise().expect("constant and idm act row by row");
                let simd = crate::traffic::simd_enabled();
                let dims = (approach.obs_dim(), approach.act_dim());
                par_chunks(obs, out, dims, |obs, out| {
                    rp.act_rows(pt, approach, simd, obs, out)
                })
            }
        }
    }

    /// The policy as a function of each observation row alone, for
    /// `constant` and `idm`; `None` for `random`, whose one stream runs in
    /// row order over the whole batch.
    pub fn row_wise(&self) -> Option<RowPolicy> {
        match *self {
            Baseline::Constant(a) => Some(RowPolicy::Constant(a)),
            Baseline::Idm(c) => Some(RowPolicy::Idm(c)),
            Baseline::Random(_) => None,
        }
    }
}

/// A built-in policy whose action depends on its observation row alone, so
/// that any split of a batch into chunks gives the same actions: what a
/// block-major rollout (`BatchEnv::rollout`) runs inside each block.
#[derive(Debug, Clone, Copy)]
pub enum RowPolicy {
    Constant(f64),
    Idm(IdmMerge),
}

impl RowPolicy {
    /// Actions for the rows of `obs` (n × obs_dim of `approach`) on the
    /// calling thread. Co-opt rows go four at a time
    /// (`Powertrain::coopt_actions_for_accel_x4`, in AVX2 vectors when
    /// `simd` is set and the CPU has it): the same values as
    /// `action_for_accel` row by row.
    pub fn act_rows(
        &self,
        pt: &Powertrain,
        approach: Approach,
        simd: bool,
        obs: &[f32],
        out: &mut [f32],
    ) {
        let (od, ad) = (approach.obs_dim(), approach.act_dim());
        match *self {
            RowPolicy::Constant(a) => {
                if approach == Approach::CoOpt {
                    return coopt_rows(pt, obs, out, od, simd, |row| (ObsView::speed(row), a));
                }
                for (row, act) in obs.chunks_exact(od).zip(out.chunks_exact_mut(ad)) {
                    pt.action_for_accel(approach, ObsView::speed(row), a, act)
                }
            }
            RowPolicy::Idm(c) => {
                if approach == Approach::CoOpt {
                    return coopt_rows(pt, obs, out, od, simd, |row| {
                        let o = ObsView::from_row(row);
                        (o.v, c.accel(&o))
                    });
                }
                for (row, act) in obs.chunks_exact(od).zip(out.chunks_exact_mut(ad)) {
                    let o = ObsView::from_row(row);
                    pt.action_for_accel(approach, o.v, c.accel(&o), act)
                }
            }
        }
    }
}

/// `f(obs chunk, action chunk)` in parallel over chunks of [`ROWS_PER_TASK`]
/// rows (`od` observation and `ad` action values per row).
fn par_chunks(
    obs: &[f32],
    out: &mut [f32],
    (od, ad): (usize, usize),
    f: impl Fn(&[f32], &mut [f32]) + Sync,
) {
    use rayon::prelude::*;
    obs.par_chunks(ROWS_PER_TASK * od)
        .zip(out.par_chunks_mut(ROWS_PER_TASK * ad))
        .for_each(|(obs, out)| f(obs, out))
}

/// Co-opt actions for the rows of `obs` (n × `od`) from each row's (speed
/// [m/s], acceleration demand [m/s²]) by `demand`, generic over it so that
/// it is inlined into the row loop (AVX2 build when `simd` and the CPU has
/// it, the same values).
fn coopt_rows(
    pt: &Powertrain,
    obs: &[f32],
    out: &mut [f32],
    od: usize,
    simd: bool,
    demand: impl Fn(&[f32]) -> (f64, f64),
) {
    #[cfg(target_arch = "x86_64")]
    if simd && crate::traffic::cpu_has_avx2_fma() {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { coopt_chunk_avx2(pt, obs, out, od, &demand) };
    }
    let _ = simd;
    coopt_chunk(pt, obs, out, od, &demand)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn coopt_chunk_avx2(
    pt: &Powertrain,
    obs: &[f32],
    out: &mut [f32],
    od: usize,
    demand: &impl Fn(&[f32]) -> (f64, f64),
) {
    coopt_chunk(pt, obs, out, od, demand)
}

#[inline(always)]
fn coopt_chunk(
    pt: &Powertrain,
    obs: &[f32],
    out: &mut [f32],
    od: usize,
    demand: &impl Fn(&[f32]) -> (f64, f64),
) {
    let rows = obs.len() / od;
    let row = |r: usize| &obs[r * od..(r + 1) * od];
    let quads = rows / 4 * 4;
    for r in (0..quads).step_by(4) {
        let d: [(f64, f64); 4] = std::array::from_fn(|j| demand(row(r + j)));
        let acts = pt.coopt_actions_for_accel_x4(d.map(|x| x.0), d.map(|x| x.1));
        for (j, act) in acts.iter().enumerate() {
            out[(r + j) * 2..(r + j) * 2 + 2].copy_from_slice(act);
        }
    }
    for r in quads..rows {
        let (v, a) = demand(row(r));
        pt.action_for_accel(Approach::CoOpt, v, a, &mut out[r * 2..r * 2 + 2]);
    }
}

/// The rule-based merging controller.
#[derive(Debug, Clone, Copy)]
pub struct IdmMerge {
    idm: IdmConsts,
    /// Desired speed [m/s].
    pub v_des: f64,
    /// Time gap the follower must have behind the merging vehicle \[s].
    pub accept_headway: f64,
    a_min: f64,
    a_max: f64,
    /// Vehicle length \[m] (`geometry.vehicle_length`).
    length: f64,
    /// Where the gap is judged \[m]: [`GAP_LEAD`] before the junction.
    decide_d: f64,
}

impl IdmMerge {
    /// The controller on `cfg`'s network: its desired speed is the speed
    /// limit, its IDM the main road's, its gap judged [`GAP_LEAD`] before
    /// `geometry.junction_start`.
    pub fn new(cfg: &Config) -> Self {
        let p = &cfg.idm;
        Self {
            idm: IdmConsts::new(p, cfg.run.dt),
            v_des: cfg.traffic.speed_limit,
            accept_headway: 1.2,
            a_min: -p.decel,
            a_max: p.accel,
            length: cfg.geometry.vehicle_length,
            decide_d: cfg.geometry.junction_start - GAP_LEAD,
        }
    }

    /// Acceleration demand [m/s²] from an unscaled observation.
    ///
    /// Follow p1 (the nearest vehicle ahead, or its projection) with the IDM.
    /// On the ramp, when the nearest follower f1 would be closer behind than
    /// s0 + v_f1·`accept_headway` at the junction entry (judged at the nominal
    /// speed max(v, 0.8·v_des)), the gap is rejected: drift towards
    /// v_f1 − 5 m/s with the free-road IDM until f1 has passed, then follow it.
    pub fn accel(&self, o: &ObsView) -> f64 {
        let (c, len, at) = (&self.idm, self.length, self.decide_d);
        let follow = |d_l: f64, v_l: f64| {
            let gap = (d_l - len - o.d).max(GAP_FLOOR);
            (c.follow_vpos(o.v, self.v_des, v_l, gap) - o.v) / c.dt
        };
        let mut a = follow(o.d_p1, o.v_p1);
        // Gap acceptance at the junction entry, judged at the nominal speed
        // (not the current one, so that slowing down does not feed back).
        let v_nom = o.v.max(self.v_des * 0.8);
        let t_merge = (at - o.d).max(0.0) / v_nom;
        let gap_f1 = (o.d - len - o.d_f1) + (v_nom - o.v_f1) * t_merge;
        if o.d < at && gap_f1 < c.min_gap + o.v_f1 * self.accept_headway {
            // Reject the gap: drift below f1's speed until it has passed.
            let v_slow = (o.v_f1 - 5.0).max(8.0);
            a = a.min((c.free_vpos(o.v, v_slow) - o.v) / c.dt);
        }
        a.clamp(self.a_min, self.a_max)
    }
}

/// Smallest gap the heuristic feeds to the IDM \[m].
const GAP_FLOOR: f64 = 0.5;
/// How far before the junction's start the controller judges the gap \[m]:
/// at d = −15 m on the study's network (junction from −13.65 m), where it
/// was tuned.
pub const GAP_LEAD: f64 = 1.35;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Config;

    /// The controller takes the config's speed limit, vehicle length and
    /// junction: on the default network its gap is judged at d = −15 m,
    /// exactly; on a free road it settles at the speed limit.
    #[test]
    fn idm_merge_follows_the_config() {
        let m = IdmMerge::new(&Config::default());
        assert_eq!((m.decide_d, m.v_des, m.length), (-15.0, 29.06, 5.0));
        let mut cfg = Config::default();
        cfg.traffic.speed_limit = 20.0;
        cfg.geometry.junction_start = -30.0;
        cfg.geometry.vehicle_length = 12.0;
        let m = IdmMerge::new(&cfg);
        assert_eq!((m.decide_d, m.v_des, m.length), (-31.35, 20.0, 12.0));
        let free = ObsView {
            d_p2: 1e6,
            v_p2: 20.0,
            d_p1: 1e6,
            v_p1: 20.0,
            d: 10.0,
            v: 20.0,
            a: 0.0,
            soc: f64::NAN,
            d_f1: -1e6,
            v_f1: 20.0,
            d_f2: -1e6,
            v_f2: 20.0,
        };
        assert!(m.accel(&free).abs() < 1e-6, "{}", m.accel(&free));
        let fast = ObsView { v: 25.0, ..free };
        assert!(m.accel(&fast) < -0.5, "above the limit it slows");
    }

    /// Co-opt actions of `constant` and `idm`, four rows at a time (AVX2
    /// where the CPU has it) and the remainder one by one, are the row-by-row
    /// `action_for_accel` values, for a row count that is no multiple of 4
    /// or of a task's rows.
    #[test]
    fn coopt_rows_equal_row_by_row_actions() {
        let cfg = Config::default();
        let pt = Powertrain::from_config(&cfg).unwrap();
        let env = crate::env::BatchEnv::new(&cfg, 2 * ROWS_PER_TASK + 7, 9).unwrap();
        let obs = crate::vecenv::VecEnv::observations(&env).to_vec();
        let n = obs.len() / 12;
        for name in ["constant:0", "constant:-4.5", "constant:1.7", "idm"] {
            let mut b = Baseline::parse(name, &cfg, 0).unwrap();
            let mut got = vec![0f32; 2 * n];
            b.act(&pt, Approach::CoOpt, &obs, &mut got);
            for r in 0..n {
                let row = &obs[r * 12..(r + 1) * 12];
                let o = ObsView::from_row(row);
                let a = match &b {
                    Baseline::Constant(a) => *a,
                    Baseline::Idm(c) => c.accel(&o),
                    Baseline::Random(_) => unreachable!(),
                };
                let mut want = [0f32; 2];
                pt.action_for_accel(Approach::CoOpt, o.v, a, &mut want);
                assert_eq!(
                    got[2 * r..2 * r + 2]
                        .iter()
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>(),
                    want.map(f32::to_bits),
                    "{name}, row {r}"
                );
            }
        }
    }

    #[test]
    fn parse_names() {
        let cfg = Config::default();
        assert!(
            matches!(Baseline::parse("constant:-4.5", &cfg, 0), Ok(Baseline::Constant(a)) if a == -4.5)
        );
        assert!(matches!(
            Baseline::parse("idm", &cfg, 0),
            Ok(Baseline::Idm(_))
        ));
        let e = Baseline::parse("greedy", &cfg, 0).unwrap_err().to_string();
        assert!(
            e.contains("constant:A") && e.contains("random") && e.contains("idm"),
            "{e}"
        );
        assert!(Baseline::parse("constant:x", &cfg, 0).is_err());
    }
}
