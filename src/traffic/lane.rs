//! One single-lane main road per environment, as columns (SPEC.md §2).
//!
//! A block of `n` environments keeps `n × cap` columns of front-bumper
//! position d [m], speed v [m/s], desired speed v0 [m/s], last acceleration
//! a [m/s²] and identifier. A single lane never reorders, so environment e's
//! vehicles occupy `e·cap .. e·cap + len[e]` front first: the leader of a
//! vehicle is the one before it. Removal at the front shifts the (short)
//! columns; insertion appends at the back. One traffic step (all vehicles plan
//! from the old state, then all move) is [`TrafficBlock::step_env`].

use super::arrivals::{ArrivalParams, Queues};
use super::idm::{move_lane, plan_lane, IdmConsts};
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

/// Main-road traffic of a block of environments.
#[derive(Debug, Clone)]
pub struct TrafficBlock {
    pub n: usize,
    pub cap: usize,
    pub d: Vec<f64>,
    pub v: Vec<f64>,
    pub v0: Vec<f64>,
    pub a: Vec<f64>,
    pub id: Vec<u32>,
    pub len: Vec<u32>,
    pub queue: Queues,
    /// Next identifier per environment (creation counter).
    pub next_id: Vec<u32>,
    /// Vehicles that found the road full (`cap` reached) and stayed queued.
    pub full: Vec<u32>,
    vpos: Vec<f64>,
}

impl TrafficBlock {
    pub fn new(road: &Road, n: usize) -> Self {
        let cap = road.cap;
        Self {
            n,
            cap,
            d: vec![0.0; n * cap],
            v: vec![0.0; n * cap],
            v0: vec![0.0; n * cap],
            a: vec![0.0; n * cap],
            id: vec![0; n * cap],
            len: vec![0; n],
            queue: Queues::new(n, road.queue_cap),
            next_id: vec![0; n],
            full: vec![0; n],
            vpos: vec![0.0; cap],
        }
    }

    /// Column range of environment `e`'s vehicles.
    #[inline(always)]
    pub fn range(&self, e: usize) -> std::ops::Range<usize> {
        let s = e * self.cap;
        s..s + self.len[e] as usize
    }

    /// Positions of environment `e`'s vehicles, front first.
    #[inline(always)]
    pub fn positions(&self, e: usize) -> &[f64] {
        &self.d[self.range(e)]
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
        let r = self.range(e);
        let c = &road.idm;
        let n = r.len();
        {
            let d = &self.d[r.clone()];
            let v = &self.v[r.clone()];
            let v0 = &self.v0[r.clone()];
            plan_lane(c, road.length, d, v, v0, &mut self.vpos);
            if let Some(m) = extra {
                // The vehicle directly behind the merging vehicle treats it as a
                // leader if it is nearer than its own leader.
                if let Some(i) = d.iter().position(|&di| di < m.d) {
                    if i == 0 || d[i - 1] > m.d {
                        let vp = c.follow_vpos(v[i], v0[i], m.v, m.d - road.length - d[i]);
                        self.vpos[i] = self.vpos[i].min(vp);
                    }
                }
            }
        }
        move_lane(
            c,
            &mut self.d[r.clone()],
            &mut self.v[r.clone()],
            &mut self.a[r.clone()],
            &self.v0[r.clone()],
            &self.vpos,
        );
        // Removal at the front (front past the road end).
        let gone = self.d[r.clone()]
            .iter()
            .take_while(|&&di| di > road.remove_d)
            .count();
        if gone > 0 {
            let s = r.start;
            for col in [&mut self.d, &mut self.v, &mut self.v0, &mut self.a] {
                col.copy_within(s + gone..s + n, s);
            }
            self.id.copy_within(s + gone..s + n, s);
            self.len[e] -= gone as u32;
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
        let s = e * self.cap;
        if len > 0 {
            let last = s + len - 1;
            let gap = self.d[last] - road.length - road.insert_d - road.idm.min_gap;
            if gap < road.idm.insertion_gap(v0, self.v[last]) {
                return false;
            }
        }
        let slot = s + len;
        self.d[slot] = road.insert_d;
        self.v[slot] = v0;
        self.v0[slot] = v0;
        self.a[slot] = 0.0;
        self.id[slot] = id;
        self.len[e] += 1;
        self.queue.pop(e);
        true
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
            let s = e * self.cap;
            let lines = (self.len[e] as usize * 8).div_ceil(64).min(4);
            for k in 0..lines {
                let o = s + k * 8;
                // SAFETY: prefetch is a hint; the addresses lie inside the columns.
                unsafe {
                    _mm_prefetch::<_MM_HINT_T0>(self.d.as_ptr().add(o) as *const i8);
                    _mm_prefetch::<_MM_HINT_T0>(self.v.as_ptr().add(o) as *const i8);
                    _mm_prefetch::<_MM_HINT_T0>(self.v0.as_ptr().add(o) as *const i8);
                    _mm_prefetch::<_MM_HINT_T0>(self.a.as_ptr().add(o) as *const i8);
                }
            }
            // SAFETY: as above.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(self.id.as_ptr().add(s) as *const i8) };
        }
    }

    /// Vehicles on the road of environment `e`.
    #[inline(always)]
    pub fn count(&self, e: usize) -> usize {
        self.len[e] as usize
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
        let i = t.range(0).start;
        t.d[i] = -40.0;
        t.v[i] = 29.0;
        let mut free = t.clone();
        t.step_env(&road, 0, Some(ExtraLeader { d: -10.0, v: 15.0 }), None);
        free.step_env(&road, 0, None, None);
        assert!(t.a[i] < -4.0, "{}", t.a[i]);
        assert!(free.a[i].abs() < 0.5);
        // A merging vehicle behind the traffic vehicle does not affect it.
        let mut behind = free.clone();
        let mut free2 = free.clone();
        behind.step_env(&road, 0, Some(ExtraLeader { d: -60.0, v: 0.0 }), None);
        free2.step_env(&road, 0, None, None);
        assert_eq!(behind.v[i], free2.v[i]);
    }
}
