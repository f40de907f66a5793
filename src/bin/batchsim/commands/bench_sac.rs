//! `batchsim bench-sac`: time one SAC update (obs 12, act 2, batch 256,
//! docs/MODEL.md §7 networks) on the fused and the candle path in the same run, and
//! batched inference of the fused actor at 256 and 4096 observations;
//! each figure is the median of five timed blocks, and the update paths
//! also report their fastest block (the two paths' blocks take turns, so
//! the speedup compares like with like).

use crate::cli::BenchSacArgs;
use anyhow::Result;
use batchsim::config::Config;
use batchsim::pipeline::bench::median;
use batchsim::sac::{Backend, Learner, Sample};
use std::process::ExitCode;
use std::time::Instant;

/// Timed blocks per measurement; the figure is the median block (shared
/// machines drift by tens of percent between seconds).
const BLOCKS: usize = 5;

/// One timed block: `iters / BLOCKS` calls of `f` [µs per call].
fn block_us(iters: usize, f: &mut impl FnMut()) -> f64 {
    let per = iters.div_ceil(BLOCKS).max(1);
    let t0 = Instant::now();
    for _ in 0..per {
        f();
    }
    t0.elapsed().as_secs_f64() * 1e6 / per as f64
}

/// Median over [`BLOCKS`] blocks of `iters / BLOCKS` calls of `f` [µs per call].
fn median_us(iters: usize, mut f: impl FnMut()) -> f64 {
    median(
        &mut (0..BLOCKS)
            .map(|_| block_us(iters, &mut f))
            .collect::<Vec<_>>(),
    )
}

/// Useful floating-point work of one update at obs 12, act 2, hidden 64,
/// batch 256, counted as 2 FLOP per multiply-add of the matmuls [FLOP].
pub fn flop_per_update(obs: usize, act: usize, h: usize, n: usize) -> f64 {
    let fwd = |i: usize, o: usize| 2.0 * (i * h + h * h + h * o) as f64 * n as f64;
    let actor = fwd(obs, 2 * act);
    let critic = fwd(obs + act, 1);
    // Critic phase: actor fwd, 2 target fwd, 2 online fwd + full backward (2×).
    let cphase = actor + 2.0 * critic + 2.0 * critic * 3.0;
    // Actor phase: actor fwd + full backward, 2 critic fwd + input backward.
    let aphase = actor * 3.0 + 2.0 * critic * 2.0;
    cphase + aphase
}

fn sample(n: usize, obs: usize, act: usize) -> Sample {
    let mut s = Sample::zeros(n, obs, act);
    for (i, v) in s.obs.iter_mut().chain(s.next_obs.iter_mut()).enumerate() {
        *v = ((i * 37 % 101) as f32 / 50.0) - 1.0;
    }
    for (i, v) in s.act.iter_mut().enumerate() {
        *v = ((i * 13 % 29) as f32 / 14.5) - 1.0;
    }
    for (i, v) in s.rew.iter_mut().enumerate() {
        *v = (i % 7) as f32 * 0.01;
    }
    s
}

fn bench_cfg(batch_norm: bool) -> Config {
    let mut cfg = Config::default();
    cfg.sac.batch_norm = batch_norm;
    cfg
}

/// One path's µs per update over its timed blocks.
#[derive(Debug, Clone, Copy)]
struct Timing {
    /// The median block.
    median: f64,
    /// The fastest block (what the machine gives in its quiet moments).
    fastest: f64,
}

impl Timing {
    fn of(blocks: &mut [f64]) -> Self {
        let fastest = blocks.iter().copied().fold(f64::INFINITY, f64::min);
        Self {
            median: median(blocks),
            fastest,
        }
    }
}

/// Both paths' µs per update: blocks of fused and candle updates take turns
/// ([`BLOCKS`] of each, `fused_iters` and `candle_iters` updates in all), so
/// that a drift of the machine's speed hits both alike; each path's median
/// and fastest block.
fn time_updates(
    cfg: &Config,
    s: &Sample,
    fused_iters: usize,
    candle_iters: usize,
) -> Result<(Timing, Timing)> {
    let mut fused = Learner::new(cfg, 12, 2, 0, Backend::Fused)?;
    let mut candle = Learner::new(cfg, 12, 2, 0, Backend::Candle)?;
    for _ in 0..fused_iters.div_ceil(10).max(3) {
        fused.update_on(s);
    }
    for _ in 0..candle_iters.div_ceil(10).max(3) {
        candle.update_on(s);
    }
    let (mut tf, mut tc) = (Vec::with_capacity(BLOCKS), Vec::with_capacity(BLOCKS));
    for _ in 0..BLOCKS {
        tf.push(block_us(fused_iters, &mut || {
            fused.update_on(s);
        }));
        tc.push(block_us(candle_iters, &mut || {
            candle.update_on(s);
        }));
    }
    Ok((Timing::of(&mut tf), Timing::of(&mut tc)))
}

fn time_inference(cfg: &Config, n: usize, iters: usize) -> Result<f64> {
    let mut l = Learner::new(cfg, 12, 2, 0, Backend::Fused)?;
    let s = sample(n, 12, 2);
    let mut out = vec![0f32; n * 2];
    l.act(&s.obs, n, false, &mut out);
    Ok(median_us(iters, || l.act(&s.obs, n, false, &mut out)))
}

/// Run the benchmark and print the figures.
pub fn run(args: BenchSacArgs) -> Result<ExitCode> {
    if args.iters == 0 {
        return Err(batchsim::Error::invalid("--iters", 0, "≥ 1".into()).into());
    }
    let threads = args.threads;
    batchsim::pipeline::with_threads(threads, || measure(args))?
}

fn measure(args: BenchSacArgs) -> Result<ExitCode> {
    let s = sample(256, 12, 2);
    let iters = args.iters.max(1);
    let cfg = bench_cfg(args.batch_norm);
    let (tf, tc) = time_updates(&cfg, &s, iters, (iters / 4).max(20))?;
    let (fused, candle) = (tf.median, tc.median);
    let inf256 = time_inference(&cfg, 256, iters * 4)?;
    let inf4096 = time_inference(&cfg, 4096, iters)?;
    let flop = flop_per_update(12, 2, 64, 256);
    let gflops = flop / (fused * 1e3);
    let threads = rayon::current_num_threads();
    if args.json {
        let j = serde_json::json!({
            "fused_us_per_update": fused,
            "candle_us_per_update": candle,
            "speedup": candle / fused,
            "fused_us_per_update_fastest_block": tf.fastest,
            "candle_us_per_update_fastest_block": tc.fastest,
            "inference_256_us": inf256,
            "inference_4096_us": inf4096,
            "mflop_per_update": flop / 1e6,
            "fused_gflop_per_s": gflops,
            "threads": threads,
            "batch_norm": args.batch_norm,
        });
        super::print_json(&j);
    } else {
        let bn = if args.batch_norm {
            ", input batch norm"
        } else {
            ""
        };
        println!("SAC update, obs 12, act 2, hidden 64, batch 256{bn}, {threads} threads");
        println!(
            "  fused   {fused:9.1} µs/update  ({:.1} MFLOP, {gflops:.1} GFLOP/s; fastest block {:.1})",
            flop / 1e6,
            tf.fastest
        );
        println!(
            "  candle  {candle:9.1} µs/update  (fastest block {:.1})",
            tc.fastest
        );
        println!("  speedup {:9.1}×", candle / fused);
        println!("inference (fused, stochastic): 256 obs {inf256:.1} µs, 4096 obs {inf4096:.1} µs");
    }
    Ok(ExitCode::SUCCESS)
}
