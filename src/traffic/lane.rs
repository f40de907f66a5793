//! One single-lane main road per environment, as columns (SPEC.md §2).
//!
//! A block of `n` environments keeps `n × stride` slots per column of
//! front-bumper position d [m], speed v [m/s], desired speed v0 [m/s] and its
//! reciprocal, last acceleration a [m/s²] and identifier. A single lane never
//! reorders, so environment e's vehicles occupy slots `0 .. len[e]` front
//! first: the leader of a vehicle is the one before it. Removal at the front
//! shifts the (short) columns; insertion appends at the back.
//!
//! One traffic step (all vehicles plan from the old state, then all move) is
//! [`step_lane`]: a single pass from the back of the lane to the front in
//! chunks of [`W`] vehicles. A chunk reads its leaders' old state before the
//! next chunk (further front) overwrites it, so plan and move fuse without a
//! scratch column. The last chunk may run past the last vehicle into the
//! columns' padding; those lanes compute garbage that is never read.

use super::arrivals::{ArrivalParams, Queues};
use super::idm::{fmin, inv_speed, IdmConsts};
use crate::config::Config;
use crate::rng::Xoshiro256PlusPlus;

/// Road constants shared by every environment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Road {
    pub idm: IdmConsts,
    pub arrivals: ArrivalParams,
    /// Vehicle length [m].
    pub length: f64,
    /// Front position of inserted vehicles [m].
    pub insert_d: f64,
    /// Vehicles whose front passes this are removed [m].
    pub remove_d: f64,
    /// Vehicle columns per environment.
    pub cap: usize,
    /// Queue capacity per environment.
    pub queue_cap: usize,
    /// Step lanes with the AVX2 kernel (true when the CPU has AVX2 and FMA;
    /// `BATCHSIM_NO_SIMD=1` turns it off, e.g. to compare both builds, which
    /// give bit-identical results).
    pub simd: bool,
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

impl Road {
    pub fn new(cfg: &Config) -> Self {
        Self {
            idm: IdmConsts::new(&cfg.idm, cfg.run.dt),
            arrivals: ArrivalParams::new(&cfg.traffic, cfg.run.dt),
            length: cfg.geometry.vehicle_length,
            insert_d: cfg.traffic.insert_d,
            remove_d: cfg.traffic.remove_d,
            cap: cfg.traffic.max_vehicles,
            queue_cap: cfg.traffic.max_queue,
            simd: std::env::var_os("BATCHSIM_NO_SIMD").is_none() && cpu_has_avx2_fma(),
        }
    }
}

/// The merging vehicle (or its projection) as a potential leader: position
/// and speed at the start of the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtraLeader {
    pub d: f64,
    pub v: f64,
}

/// Vehicles per chunk of the lane step (one AVX2 vector of f64).
pub const W: usize = 4;
/// f64 columns: d, v, v0, 1/v0, a.
const COLS: usize = 5;
const D: usize = 0;
const V: usize = 1;
const V0: usize = 2;
const IV0: usize = 3;
const A: usize = 4;

/// One environment's vehicles, front first.
#[derive(Debug, Clone, Copy)]
pub struct LaneView<'a> {
    /// Front-bumper positions [m].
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

    /// Index in `cols` of environment `e`'s column `c`, slot 0.
    #[inline(always)]
    fn at(&self, e: usize, c: usize) -> usize {
        (c * self.n + e) * self.stride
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

    /// One traffic step of environment `e` (SPEC.md §2 steps 1–5):
    /// plan from the old state with the direct leader and, when given, the
    /// merging vehicle as an extra leader of the vehicle directly behind it;
    /// move; remove vehicles past `remove_d`; queue the created vehicle
    /// (`created` = speed factor, if one was created this step); insert the
    /// queue's head when SUMO's insertion check passes. Returns true when a
    /// vehicle was inserted.
    #[inline(always)]
    pub fn step_env(
        &mut self,
        road: &Road,
        e: usize,
        extra: Option<ExtraLeader>,
        created: Option<f64>,
    ) -> bool {
        let n = self.len[e] as usize;
        if n > 0 {
            let w = |c: usize| {
                let s = (c * self.n + e) * self.stride;
                s..s + n + W
            };
            // Split the column vector into the five columns' windows.
            let (dc, rest) = self.cols.split_at_mut(w(V).start);
            let (vc, rest) = rest.split_at_mut(w(V0).start - w(V).start);
            let (v0c, rest) = rest.split_at_mut(w(IV0).start - w(V0).start);
            let (iv0c, ac) = rest.split_at_mut(w(A).start - w(IV0).start);
            let m = n + W;
            let dc = &mut dc[w(D)];
            step_lane(
                &road.idm,
                road.simd,
                road.length,
                dc,
                &mut vc[..m],
                &mut ac[..m],
                &v0c[..m],
                &iv0c[..m],
                n,
                extra,
            );
            // Removal at the front (front past the road end).
            let gone = dc[..n].iter().take_while(|&&di| di > road.remove_d).count();
            if gone > 0 {
                self.remove_front(e, gone);
            }
        }
        if let Some(f) = created {
            let id = self.next_id[e];
            self.next_id[e] += 1;
            self.queue.push(e, road.arrivals.speed_limit * f, id);
        }
        self.try_insert(road, e)
    }

    /// Insert the head of environment `e`'s queue if SUMO's check passes.
    #[inline(always)]
    fn try_insert(&mut self, road: &Road, e: usize) -> bool {
        let Some((v0, id)) = self.queue.front(e) else {
            return false;
        };
        let len = self.len[e] as usize;
        if len == self.cap {
            self.full[e] += 1;
            return false;
        }
        if len > 0 {
            let d_last = self.cols[self.at(e, D) + len - 1];
            let v_last = self.cols[self.at(e, V) + len - 1];
            let gap = d_last - road.length - road.insert_d - road.idm.min_gap;
            if gap < road.idm.insertion_gap(v0, v_last) {
                return false;
            }
        }
        for (c, x) in [
            (D, road.insert_d),
            (V, v0),
            (V0, v0),
            (IV0, inv_speed(v0)),
            (A, 0.0),
        ] {
            let k = self.at(e, c) + len;
            self.cols[k] = x;
        }
        self.id[e * self.stride + len] = id;
        self.len[e] += 1;
        self.queue.pop(e);
        true
    }

    /// Drop environment `e`'s first `gone` vehicles (shift the short columns).
    #[inline(never)]
    fn remove_front(&mut self, e: usize, gone: usize) {
        let n = self.len[e] as usize;
        for c in 0..COLS {
            let s = self.at(e, c);
            self.cols.copy_within(s + gone..s + n, s);
        }
        let s = e * self.stride;
        self.id.copy_within(s + gone..s + n, s);
        self.len[e] -= gone as u32;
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
            for c in 0..COLS {
                let o = self.at(e, c);
                for k in 0..lines {
                    fetch(self.cols[o + k * 8..].as_ptr() as *const u8);
                }
            }
            let s = e * self.stride;
            fetch(self.id[s..].as_ptr() as *const u8);
            self.queue.prefetch(e);
        }
    }

    /// Vehicles on the road of environment `e`.
    #[inline(always)]
    pub fn count(&self, e: usize) -> usize {
        self.len[e] as usize
    }
}

/// One traffic step of one lane (SPEC.md §2 steps 1–3): plan every vehicle
/// from the old state (vehicle 0 on a free road, vehicle i behind i − 1, and
/// the vehicle directly behind `extra` also behind it when `extra` is nearer
/// than its own leader), finalise, move.
///
/// The columns hold the lane's `n` vehicles front first followed by at least
/// `W − 1` padding slots, which the last chunk may overwrite with garbage.
/// Several leaders combine by the smallest v_pos; since finalising is
/// monotone in v_pos, the extra leader is applied as a smallest-speed fix-up
/// after the pass, which gives exactly the same result.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn step_lane(
    c: &IdmConsts,
    simd: bool,
    length: f64,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
    inv_v0: &[f64],
    n: usize,
    extra: Option<ExtraLeader>,
) {
    if c.delta == 4.0 {
        step_lane_d::<true>(c, simd, length, d, v, a, v0, inv_v0, n, extra)
    } else {
        step_lane_d::<false>(c, false, length, d, v, a, v0, inv_v0, n, extra)
    }
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn step_lane_d<const D4: bool>(
    c: &IdmConsts,
    simd: bool,
    length: f64,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
    inv_v0: &[f64],
    n: usize,
    extra: Option<ExtraLeader>,
) {
    if n == 0 {
        return;
    }
    let m = n + W - 1;
    let (d, v, a, v0, inv_v0) = (
        &mut d[..m],
        &mut v[..m],
        &mut a[..m],
        &v0[..m],
        &inv_v0[..m],
    );
    let inv_dt = 1.0 / c.dt;
    // The extra leader's plan, from the old state of its follower.
    let fix = extra.and_then(|x| {
        let i = d[..n].iter().position(|&di| di < x.d)?;
        (i == 0 || d[i - 1] > x.d).then(|| {
            let vp = c.follow_vpos_inv::<D4>(v[i], inv_v0[i], x.v, x.d - length - d[i]);
            (i, v[i], d[i], vp)
        })
    });
    // Followers 1..n, back to front in chunks [k, k + W): each chunk reads
    // its leaders at k − 1 .. k + W − 1 before the next chunk writes them.
    #[cfg(target_arch = "x86_64")]
    if D4 && simd {
        // SAFETY: `simd` is set only when the CPU has AVX2 and FMA
        // (`Road::simd`); the slices hold n + W − 1 values.
        unsafe { followers_avx2(c, length, d, v, a, v0, inv_v0, n) };
    } else {
        followers::<D4>(c, length, d, v, a, v0, inv_v0, n);
    }
    #[cfg(not(target_arch = "x86_64"))]
    followers::<D4>(c, length, d, v, a, v0, inv_v0, n);
    // The front vehicle drives on a free road.
    let vn = c.finalize(v[0], v0[0], c.free_vpos_inv(v[0], v0[0], inv_v0[0]));
    a[0] = (vn - v[0]) * inv_dt;
    v[0] = vn;
    d[0] += vn * c.dt;
    if let Some((i, v_old, d_old, vp)) = fix {
        let vx = fmin(c.finalize(v_old, v0[i], vp), v[i]);
        a[i] = (vx - v_old) * inv_dt;
        v[i] = vx;
        d[i] = d_old + vx * c.dt;
    }
}

/// The follower part of [`step_lane`], portable: vehicles 1..n, back to
/// front in chunks of `W` (n + W − 1 slots).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn followers<const D4: bool>(
    c: &IdmConsts,
    length: f64,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
    inv_v0: &[f64],
    n: usize,
) {
    let inv_dt = 1.0 / c.dt;
    for j in (0..(n - 1).div_ceil(W)).rev() {
        let k = 1 + j * W;
        let lead = k - 1..k - 1 + W;
        let own = k..k + W;
        let dl: [f64; W] = d[lead.clone()].try_into().unwrap();
        let vl: [f64; W] = v[lead].try_into().unwrap();
        let dd: [f64; W] = d[own.clone()].try_into().unwrap();
        let vv: [f64; W] = v[own.clone()].try_into().unwrap();
        let vv0: [f64; W] = v0[own.clone()].try_into().unwrap();
        let iv: [f64; W] = inv_v0[own].try_into().unwrap();
        let mut vn = [0.0; W];
        for l in 0..W {
            let vp = c.follow_vpos_inv::<D4>(vv[l], iv[l], vl[l], dl[l] - length - dd[l]);
            vn[l] = c.finalize(vv[l], vv0[l], vp);
        }
        for l in 0..W {
            a[k + l] = (vn[l] - vv[l]) * inv_dt;
            v[k + l] = vn[l];
            d[k + l] = dd[l] + vn[l] * c.dt;
        }
    }
}

/// [`followers`] for δ = 4 with AVX2 vectors of four f64: the same
/// operations in the same order (no FMA contraction), hence bit-identical
/// results.
///
/// # Safety
/// The CPU must have AVX2 and FMA; every slice must hold n + W − 1 values.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2,fma")]
unsafe fn followers_avx2(
    c: &IdmConsts,
    length: f64,
    d: &mut [f64],
    v: &mut [f64],
    a: &mut [f64],
    v0: &[f64],
    inv_v0: &[f64],
    n: usize,
) {
    use std::arch::x86_64::*;
    let m = n + W - 1;
    assert!(d.len() >= m && v.len() >= m && a.len() >= m && v0.len() >= m && inv_v0.len() >= m);
    let (pd, pv, pa, pv0, piv) = (
        d.as_mut_ptr(),
        v.as_mut_ptr(),
        a.as_mut_ptr(),
        v0.as_ptr(),
        inv_v0.as_ptr(),
    );
    let k = _mm256_set1_pd;
    let (len, tau, min_gap, inv2, eps) = (
        k(length),
        k(c.tau),
        k(c.min_gap),
        k(c.inv_two_sqrt_ab),
        k(super::idm::GAP_EPS),
    );
    let (accel, dt, inv_dt, edv) = (k(c.accel), k(c.dt), k(1.0 / c.dt), k(c.emergency_dv));
    let (zero, one) = (_mm256_setzero_pd(), k(1.0));
    for j in (0..(n - 1).div_ceil(W)).rev() {
        let i = 1 + j * W;
        // SAFETY: i − 1 + W ≤ n + W − 2 < m; the caller guarantees the features.
        unsafe {
            let dl = _mm256_loadu_pd(pd.add(i - 1));
            let vl = _mm256_loadu_pd(pv.add(i - 1));
            let dd = _mm256_loadu_pd(pd.add(i));
            let vv = _mm256_loadu_pd(pv.add(i));
            let vv0 = _mm256_loadu_pd(pv0.add(i));
            let iv = _mm256_loadu_pd(piv.add(i));
            // IdmConsts::follow_vpos_inv::<true>, operation by operation.
            let gap = _mm256_sub_pd(_mm256_sub_pd(dl, len), dd);
            let dyn_gap = _mm256_add_pd(
                _mm256_mul_pd(vv, tau),
                _mm256_mul_pd(_mm256_mul_pd(vv, _mm256_sub_pd(vv, vl)), inv2),
            );
            let s_star = _mm256_add_pd(min_gap, _mm256_max_pd(dyn_gap, zero));
            let s = _mm256_max_pd(gap, eps);
            let r = _mm256_mul_pd(vv, iv);
            let r2 = _mm256_mul_pd(r, r);
            let r4 = _mm256_mul_pd(r2, r2);
            let q = _mm256_div_pd(_mm256_mul_pd(s_star, s_star), _mm256_mul_pd(s, s));
            let acc = _mm256_mul_pd(accel, _mm256_sub_pd(_mm256_sub_pd(one, r4), q));
            let vpos = _mm256_max_pd(_mm256_add_pd(vv, _mm256_mul_pd(acc, dt)), zero);
            // IdmConsts::finalize.
            let v_hi = _mm256_min_pd(vpos, vv0);
            let v_lo = _mm256_max_pd(_mm256_sub_pd(vv, edv), zero);
            let vn = _mm256_max_pd(v_lo, v_hi);
            _mm256_storeu_pd(pa.add(i), _mm256_mul_pd(_mm256_sub_pd(vn, vv), inv_dt));
            _mm256_storeu_pd(pv.add(i), vn);
            _mm256_storeu_pd(pd.add(i), _mm256_add_pd(dd, _mm256_mul_pd(vn, dt)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{SeedableRng, Xoshiro256PlusPlus};

    #[test]
    fn random_traffic_is_ordered_and_spaced() {
        let cfg = Config::default();
        let road = Road::new(&cfg);
        let mut t = TrafficBlock::new(&road, 1);
        let mut g = Xoshiro256PlusPlus::seed_from_u64(11);
        let mut counts = 0usize;
        for step in 0..6000 {
            t.step_env_random(&road, 0, &mut g, None);
            let d = t.positions(0);
            for w in d.windows(2) {
                assert!(w[0] - 5.0 - w[1] > 0.0, "overlap at step {step}");
            }
            assert!(d.iter().all(|&x| x >= road.insert_d && x <= road.remove_d));
            counts += t.count(0);
        }
        let mean = counts as f64 / 6000.0;
        // SPEC/PERFORMANCE: about 18 vehicles on the road on average.
        assert!((8.0..30.0).contains(&mean), "{mean}");
    }

    #[test]
    fn merger_projection_slows_its_follower() {
        let cfg = Config::default();
        let road = Road::new(&cfg);
        let mut t = TrafficBlock::new(&road, 1);
        // One vehicle at −40 m, 29 m/s; merging vehicle at −10 m, 15 m/s.
        t.step_env(&road, 0, None, Some(1.0));
        t.set_vehicle(0, 0, -40.0, 29.0);
        let mut free = t.clone();
        t.step_env(&road, 0, Some(ExtraLeader { d: -10.0, v: 15.0 }), None);
        free.step_env(&road, 0, None, None);
        assert!(t.lane(0).a[0] < -4.0, "{}", t.lane(0).a[0]);
        assert!(free.lane(0).a[0].abs() < 0.5);
        // A merging vehicle behind the traffic vehicle does not affect it.
        let mut behind = free.clone();
        let mut free2 = free.clone();
        behind.step_env(&road, 0, Some(ExtraLeader { d: -60.0, v: 0.0 }), None);
        free2.step_env(&road, 0, None, None);
        assert_eq!(behind.lane(0).v[0], free2.lane(0).v[0]);
    }

    /// A bare lane of `n` vehicles plus padding, stepped `steps` times.
    struct Lane {
        d: Vec<f64>,
        v: Vec<f64>,
        a: Vec<f64>,
        v0: Vec<f64>,
        iv: Vec<f64>,
    }

    impl Lane {
        fn new(d: &[f64], v: &[f64], v0: &[f64]) -> Self {
            let pad = |x: &[f64]| [x, &[0.0; W][..]].concat();
            Self {
                d: pad(d),
                v: pad(v),
                a: vec![0.0; d.len() + W],
                v0: pad(v0),
                iv: pad(&v0.iter().map(|&x| inv_speed(x)).collect::<Vec<_>>()),
            }
        }
        fn step(&mut self, c: &IdmConsts, n: usize) {
            step_lane(
                c,
                false,
                5.0,
                &mut self.d,
                &mut self.v,
                &mut self.a,
                &self.v0,
                &self.iv,
                n,
                None,
            );
        }
    }

    #[test]
    fn empty_road_approaches_desired_speed() {
        let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
        let mut l = Lane::new(&[0.0], &[10.0], &[30.0]);
        for _ in 0..600 {
            l.step(&c, 1);
            assert!(l.v[0] <= 30.0 && l.a[0] <= 2.6 + 1e-12);
        }
        assert!((l.v[0] - 30.0).abs() < 0.3, "{}", l.v[0]);
    }

    #[test]
    fn follower_never_hits_stopped_leader() {
        let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
        // Leader stopped at 100 m; follower at 25 m/s from 0 m: emergency braking must suffice.
        let mut l = Lane::new(&[100.0, 0.0], &[0.0, 25.0], &[1e-9, 29.0]);
        for _ in 0..600 {
            l.step(&c, 2);
            let gap = l.d[0] - 5.0 - l.d[1];
            assert!(gap > 0.0, "collision: gap {gap}");
            assert!(l.a[1] >= -9.0 - 1e-9);
        }
        assert!(l.v[1] < 0.5 && l.d[0] - 5.0 - l.d[1] < 5.0);
    }

    /// The chunked back-to-front pass equals the textbook two-phase step
    /// (all plan from the old state, then all move), for every lane length
    /// around the chunk width, with and without the extra leader.
    #[test]
    fn chunked_pass_equals_two_phase_step() {
        let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
        let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
        let mut bound = 0;
        for n in 1..=13 {
            for with_extra in [false, true] {
                let mut d = vec![0.0; n];
                let mut x = 250.0;
                for di in d.iter_mut() {
                    *di = x;
                    x -= 7.0 + 40.0 * crate::rng::uniform(&mut g);
                }
                let v: Vec<f64> = (0..n).map(|_| 29.0 * crate::rng::uniform(&mut g)).collect();
                let v0: Vec<f64> = (0..n)
                    .map(|_| 25.0 + 8.0 * crate::rng::uniform(&mut g))
                    .collect();
                let extra = with_extra.then(|| ExtraLeader {
                    d: (d[n / 2] + d[n - 1]) / 2.0 - 1.0,
                    v: 3.0,
                });
                // Reference: plan all from the old state, then move.
                let mut vpos: Vec<f64> = (0..n)
                    .map(|i| {
                        if i == 0 {
                            c.free_vpos(v[0], v0[0])
                        } else {
                            c.follow_vpos(v[i], v0[i], v[i - 1], d[i - 1] - 5.0 - d[i])
                        }
                    })
                    .collect();
                if let Some(m) = extra {
                    if let Some(i) = d.iter().position(|&di| di < m.d) {
                        if i == 0 || d[i - 1] > m.d {
                            let vp = c.follow_vpos(v[i], v0[i], m.v, m.d - 5.0 - d[i]);
                            bound += (vp < vpos[i]) as usize;
                            vpos[i] = vpos[i].min(vp);
                        }
                    }
                }
                let vn: Vec<f64> = (0..n).map(|i| c.finalize(v[i], v0[i], vpos[i])).collect();
                // Both builds (portable, and AVX2 where the CPU has it).
                for simd in [false, cpu_has_avx2_fma()] {
                    let mut l = Lane::new(&d, &v, &v0);
                    step_lane(
                        &c, simd, 5.0, &mut l.d, &mut l.v, &mut l.a, &l.v0, &l.iv, n, extra,
                    );
                    for i in 0..n {
                        assert_eq!(l.v[i], vn[i], "n {n} i {i} extra {with_extra} simd {simd}");
                        assert_eq!(l.d[i], d[i] + vn[i] * 0.1);
                        assert_eq!(l.a[i], (vn[i] - v[i]) * (1.0 / 0.1));
                    }
                }
            }
        }
        // The extra leader bound (lowered the plan) in most lanes.
        assert!(bound >= 10, "{bound}");
    }
}
