//! One single-lane main road per environment, as columns (docs/MODEL.md §2).
//!
//! A block of `n` environments keeps `n × stride` slots per column of
//! front-bumper position d \[m], speed v [m/s], desired speed v0 [m/s] and its
//! reciprocal, last acceleration a [m/s²] and identifier. A single lane never
//! reorders, so environment e's vehicles occupy slots `0 .. len[e]` front
//! first: the leader of a vehicle is the one before it. Removal at the front
//! shifts the (short) columns; insertion appends at the back.
//!
//! One traffic step of one environment is [`TrafficBlock::step_env`]; the
//! IDM pass over its lane is `kernel::step_lane`. Both work on the
//! environment's columns borrowed as an `EnvLane` (`env_lane`), which the
//! inter-episode buffer and the warm-up ([`TrafficBlock::run_quiet`]) borrow
//! once for all their steps. A block's columns (padding slots included),
//! counters and queues can be saved and restored losslessly (resume).

use super::arrivals::{ArrivalParams, Queues};
use super::env_lane::EnvLane;
use super::idm::IdmConsts;
pub use super::junction::Junction;
pub use super::kernel::{Isa, W};
pub use super::kernel512::cpu_has_avx512;
use crate::config::Config;
use crate::error::Result;
use crate::rng::Xoshiro256PlusPlus;
use crate::snapshot::{Reader, Writer};

/// Road constants shared by every environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Road {
    pub idm: IdmConsts,
    pub arrivals: ArrivalParams,
    /// Vehicle length \[m].
    pub length: f64,
    /// The junction, for the leader rules around the merging vehicle.
    pub junction: Junction,
    /// Front position of inserted vehicles \[m].
    pub insert_d: f64,
    /// Vehicles whose front passes this are removed \[m].
    pub remove_d: f64,
    /// Vehicle columns per environment.
    pub cap: usize,
    /// Queue capacity per environment.
    pub queue_cap: usize,
    /// Step lanes with the AVX2 kernel (true when the CPU has AVX2 and FMA;
    /// `BATCHSIM_NO_SIMD=1` turns it off, e.g. to compare both builds, which
    /// give bit-identical results).
    pub simd: bool,
    /// With `simd`, run the lanes' follower pass eight vehicles at a time
    /// with AVX-512 (where the CPU has AVX-512 F and VL, unless
    /// `BATCHSIM_NO_AVX512=1`; bit-identical results again).
    pub avx512: bool,
}

/// True when the CPU can run the AVX2+FMA builds of the steps (checked once,
/// when the road is built, not on every step).
pub fn cpu_has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// True when the AVX2+FMA builds of the hot loops are to be used: the CPU
/// has them and `BATCHSIM_NO_SIMD` is not set (both give bit-identical
/// results; the variable is there to compare them).
pub fn simd_enabled() -> bool {
    std::env::var_os("BATCHSIM_NO_SIMD").is_none() && cpu_has_avx2_fma()
}

impl Road {
    pub fn new(cfg: &Config) -> Self {
        let simd = simd_enabled();
        Self {
            idm: IdmConsts::new(&cfg.idm, cfg.run.dt),
            arrivals: ArrivalParams::new(&cfg.traffic, cfg.run.dt),
            length: cfg.geometry.vehicle_length,
            junction: Junction {
                start: cfg.geometry.junction_start,
                end: cfg.geometry.junction_end,
                gap_offset: cfg.geometry.junction_gap_offset,
            },
            insert_d: cfg.traffic.insert_d,
            remove_d: cfg.traffic.remove_d,
            cap: cfg.traffic.max_vehicles,
            queue_cap: cfg.traffic.max_queue,
            simd,
            avx512: simd && std::env::var_os("BATCHSIM_NO_AVX512").is_none() && cpu_has_avx512(),
        }
    }

    /// These constants for lane steps taken outside `EnvBlock::step` (the
    /// replay, benchmarks): the AVX-512 pass is always inlined and fast only
    /// inside a function compiled with its features, which the step is, so
    /// elsewhere the AVX2 pass runs instead (the same results).
    pub fn outside_step(mut self) -> Self {
        self.avx512 = false;
        self
    }

    /// The build of the follower pass these flags select.
    #[inline(always)]
    pub fn isa(&self) -> Isa {
        match (self.simd, self.avx512) {
            (true, true) => Isa::Avx512,
            (true, false) => Isa::Avx2,
            (false, _) => Isa::Portable,
        }
    }
}

/// A merging vehicle (or its projection) as a potential leader: front
/// position d \[m] and speed v [m/s] at the start of the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtraLeader {
    pub d: f64,
    pub v: f64,
}

/// f64 columns: d, v, v0, 1/v0, a.
pub(super) const COLS: usize = 5;
const D: usize = 0;
const V: usize = 1;
const V0: usize = 2;
const IV0: usize = 3;
const A: usize = 4;

/// One environment's vehicles, front first.
#[derive(Debug, Clone, Copy)]
pub struct LaneView<'a> {
    /// Front-bumper positions \[m].
    pub d: &'a [f64],
    /// Speeds [m/s].
    pub v: &'a [f64],
    /// Desired speeds [m/s].
    pub v0: &'a [f64],
    /// Accelerations over the last step [m/s²].
    pub a: &'a [f64],
    /// Identifiers (creation order).
    pub id: &'a [u32],
}

/// Main-road traffic of a block of environments.
///
/// Column c of environment e is `cols[c·n·stride + e·stride ..]`: the
/// environments of one column lie next to each other (neighbouring
/// environments share pages), each holding `len[e]` vehicles front first
/// plus a chunk of padding.
#[derive(Debug, Clone)]
pub struct TrafficBlock {
    pub n: usize,
    /// Most vehicles on one road.
    pub cap: usize,
    /// Slots per environment and column (cap + W, rounded up to 8).
    stride: usize,
    cols: Vec<f64>,
    id: Vec<u32>,
    len: Vec<u32>,
    pub queue: Queues,
    /// Next identifier per environment (creation counter).
    pub next_id: Vec<u32>,
    /// Vehicles that found the road full (`cap` reached) and stayed queued.
    pub full: Vec<u32>,
}

impl TrafficBlock {
    pub fn new(road: &Road, n: usize) -> Self {
        let cap = road.cap;
        // Rounded up to whole cache lines, so every window starts on a line.
        let stride = (cap + W).next_multiple_of(8);
        Self {
            n,
            cap,
            stride,
            cols: vec![0.0; n * COLS * stride],
            id: vec![0; n * stride],
            len: vec![0; n],
            queue: Queues::new(n, road.queue_cap),
            next_id: vec![0; n],
            full: vec![0; n],
        }
    }

    /// Bytes [`TrafficBlock::new`] allocates for `n` environments of roads
    /// of `cap` vehicles and queues of `queue_cap` (the memory check before
    /// large allocations, `crate::mem::ensure_fits`).
    pub fn bytes_for(cap: usize, queue_cap: usize, n: usize) -> u64 {
        let stride = (cap + W).next_multiple_of(8) as u64;
        // cols (COLS f64 columns) and id, then len, next_id, full.
        let per_env = COLS as u64 * stride * 8 + stride * 4 + 3 * 4;
        (n as u64)
            .saturating_mul(per_env)
            .saturating_add(Queues::bytes_for(n, queue_cap))
    }

    /// Index in `cols` of environment `e`'s column `c`, slot 0.
    #[inline(always)]
    fn at(&self, e: usize, c: usize) -> usize {
        (c * self.n + e) * self.stride
    }

    /// Environment `e`'s positions with the padding behind them (n + W − 1
    /// slots), for the vector scans (`scan`).
    #[inline(always)]
    pub fn d_window(&self, e: usize) -> &[f64] {
        let s = self.at(e, D);
        &self.cols[s..s + self.len[e] as usize + W - 1]
    }

    /// Environment `e`'s vehicles.
    #[inline(always)]
    pub fn lane(&self, e: usize) -> LaneView<'_> {
        let n = self.len[e] as usize;
        let col = |c: usize| &self.cols[self.at(e, c)..self.at(e, c) + n];
        let s = e * self.stride;
        LaneView {
            d: col(D),
            v: col(V),
            v0: col(V0),
            a: col(A),
            id: &self.id[s..s + n],
        }
    }

    /// Positions of environment `e`'s vehicles, front first.
    #[inline(always)]
    pub fn positions(&self, e: usize) -> &[f64] {
        self.lane(e).d
    }

    /// Overwrite vehicle `i` of environment `e` (position, speed), for tests
    /// and tools that set up a scene.
    pub fn set_vehicle(&mut self, e: usize, i: usize, d: f64, v: f64) {
        assert!(i < self.len[e] as usize, "vehicle {i} of {}", self.len[e]);
        let (kd, kv) = (self.at(e, D) + i, self.at(e, V) + i);
        self.cols[kd] = d;
        self.cols[kv] = v;
    }

    /// One traffic step of environment `e` (docs/MODEL.md §2 steps 1–5):
    /// plan from the old state with SUMO's leaders (the vehicle ahead, the
    /// last vehicles of the later lane segments and, when given, the merging
    /// vehicle by the junction rules, `junction`); move; remove vehicles past
    /// `remove_d`; queue the created vehicle (`created` = speed factor, if one
    /// was created this step); insert the queue's head when SUMO's insertion
    /// check passes. Returns true when a vehicle was inserted.
    #[inline(always)]
    pub fn step_env(
        &mut self,
        road: &Road,
        e: usize,
        extra: Option<ExtraLeader>,
        created: Option<f64>,
    ) -> bool {
        self.step_env_a(road, e, extra.as_slice(), created, true)
    }

    /// [`TrafficBlock::step_env`] among any number of merging vehicles
    /// (replays of recorded ones).
    pub fn step_env_merging(
        &mut self,
        road: &Road,
        e: usize,
        ms: &[ExtraLeader],
        created: Option<f64>,
    ) -> bool {
        self.step_env_a(road, e, ms, created, true)
    }

    /// [`TrafficBlock::step_env`], writing the reported accelerations only
    /// when `accel` is set (positions and speeds are the same either way).
    #[inline(always)]
    fn step_env_a(
        &mut self,
        road: &Road,
        e: usize,
        ms: &[ExtraLeader],
        created: Option<f64>,
        accel: bool,
    ) -> bool {
        self.env_lane(e).step(road, ms, created, accel)
    }

    /// Environment `e`'s columns, borrowed once for one or many steps.
    #[inline(always)]
    fn env_lane(&mut self, e: usize) -> EnvLane<'_> {
        let (s, plane) = (self.stride, self.n * self.stride);
        // Column c's window starts c planes after column 0's (D, V, V0, IV0,
        // A in order).
        const _: () = assert!(D == 0 && V == 1 && V0 == 2 && IV0 == 3 && A == 4 && COLS == 5);
        let (d, rest) = self.cols[e * s..].split_at_mut(plane);
        let (v, rest) = rest.split_at_mut(plane);
        let (v0, rest) = rest.split_at_mut(plane);
        let (inv_v0, a) = rest.split_at_mut(plane);
        let (d, v, v0, inv_v0, a) = (
            &mut d[..s],
            &mut v[..s],
            &mut v0[..s],
            &mut inv_v0[..s],
            &mut a[..s],
        );
        EnvLane {
            e,
            cap: self.cap,
            d,
            v,
            v0,
            inv_v0,
            a,
            stride: s,
            id: &mut self.id,
            len: &mut self.len[e],
            next_id: &mut self.next_id,
            full: &mut self.full,
            queue: &mut self.queue,
        }
    }

    /// Draw this step's creation for environment `e` and step it.
    #[inline(always)]
    pub fn step_env_random(
        &mut self,
        road: &Road,
        e: usize,
        rng: &mut Xoshiro256PlusPlus,
        extra: Option<ExtraLeader>,
    ) -> bool {
        let created = road.arrivals.draw_creation(rng);
        self.step_env(road, e, extra, created)
    }

    /// [`TrafficBlock::step_env_random`] without a merging vehicle and
    /// without writing the reported accelerations, which keep stale values:
    /// one step of the warm-up or the inter-episode buffer (which run many
    /// at once with [`TrafficBlock::run_quiet`]), where nobody reads them
    /// before the next [`TrafficBlock::step_env_random`] writes every one
    /// (an inserted vehicle gets 0, as always). Positions, speeds, the queue
    /// and the stream advance exactly as with `step_env_random(.., None)`.
    #[inline(always)]
    pub fn step_env_random_quiet(
        &mut self,
        road: &Road,
        e: usize,
        rng: &mut Xoshiro256PlusPlus,
    ) -> bool {
        let created = road.arrivals.draw_creation(rng);
        self.step_env_a(road, e, &[], created, false)
    }

    /// `steps` times [`TrafficBlock::step_env_random_quiet`] (the warm-up
    /// and the inter-episode buffer), with the environment's columns and
    /// stream borrowed once for all of them (the same steps, in order).
    #[inline(always)]
    pub fn run_quiet(&mut self, road: &Road, e: usize, rng: &mut Xoshiro256PlusPlus, steps: u32) {
        let mut lane = self.env_lane(e);
        let mut r = rng.clone();
        for _ in 0..steps {
            let created = road.arrivals.draw_creation(&mut r);
            lane.step(road, &[], created, false);
        }
        *rng = r;
    }

    /// Hint the CPU to fetch environment `e`'s hot columns into cache (the
    /// batched step calls this one environment ahead; with thousands of
    /// environments the traffic state does not fit in L2).
    #[inline(always)]
    pub fn prefetch(&self, e: usize) {
        #[cfg(target_arch = "x86_64")]
        if e < self.n {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let lines = ((self.len[e] as usize + W) * 8).div_ceil(64).min(4);
            let fetch = |p: *const u8| {
                // SAFETY: prefetch is only a hint.
                unsafe { _mm_prefetch::<_MM_HINT_T0>(p as *const i8) }
            };
            // Addresses by pointer arithmetic, without bounds checks: a
            // prefetch never faults, and every line lies in the column anyway.
            let base = self.cols.as_ptr().wrapping_add(e * self.stride);
            let plane = self.n * self.stride;
            for c in 0..COLS {
                let col = base.wrapping_add(c * plane);
                for k in 0..lines {
                    fetch(col.wrapping_add(k * 8) as *const u8);
                }
            }
            let s = e * self.stride;
            fetch(self.id[s..].as_ptr() as *const u8);
            // The queue is usually empty (an arrival is mostly inserted at
            // once); its head is read only when it is not.
            if !self.queue.is_empty(e) {
                self.queue.prefetch(e);
            }
        }
    }

    /// Vehicles on the road of environment `e`.
    #[inline(always)]
    pub fn count(&self, e: usize) -> usize {
        self.len[e] as usize
    }

    /// Append the whole block (every slot of every column, counters, queues)
    /// to a snapshot.
    pub fn save_state<W: std::io::Write>(&self, w: &mut Writer<W>) {
        w.u64("traffic.cap", self.cap as u64);
        w.u64("traffic.stride", self.stride as u64);
        w.f64s("traffic.cols", &self.cols);
        w.u32s("traffic.id", &self.id);
        w.u32s("traffic.len", &self.len);
        w.u32s("traffic.next_id", &self.next_id);
        w.u32s("traffic.full", &self.full);
        self.queue.save_state(w);
    }

    /// Read a block written by [`save_state`](Self::save_state) from a block
    /// of the same shape (vehicle counts are checked against the capacity).
    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<()> {
        r.expect("traffic.cap", self.cap as u64, "traffic.max_vehicles")?;
        r.expect("traffic.stride", self.stride as u64, "lane stride")?;
        r.f64s_into("traffic.cols", &mut self.cols)?;
        r.u32s_into("traffic.id", &mut self.id)?;
        r.u32s_into("traffic.len", &mut self.len)?;
        r.u32s_into("traffic.next_id", &mut self.next_id)?;
        r.u32s_into("traffic.full", &mut self.full)?;
        if self.len.iter().any(|&l| l as usize > self.cap) {
            return Err(r.error("vehicle count beyond traffic.max_vehicles"));
        }
        self.queue.load_state(r)
    }
}

#[cfg(test)]
#[path = "lane_tests.rs"]
mod tests;
