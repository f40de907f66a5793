//! Vehicle creation and insertion at the main road's start (docs/MODEL.md §2, step 5).
//!
//! SUMO's `<flow probability=…>`: every step, with probability rate·Δt, one
//! vehicle is created with a speed factor f ~ N(mean, std) re-drawn until it
//! lies in [min, max] and rounded to 4 decimals; its desired speed is
//! v0 = limit·f. Created vehicles wait in a FIFO queue; the head is inserted
//! with its front at `insert_d` and speed v0 only if SUMO's IDM
//! `insertionFollowSpeed` check passes against the last vehicle on the road
//! (after this step's movement): gap − s0 ≥ max(0, v0·T + v0·(v0 − v_l)/(2√(ab))).
//! The queues' columns can be saved and restored losslessly (resume).

use crate::config::Traffic;
use crate::error::Result;
use crate::rng::{
    box_muller, box_muller_approx, box_muller_uniforms, normal, uniform, Xoshiro256PlusPlus,
    BOX_MULLER_APPROX_ERR,
};
use crate::snapshot::{Reader, Writer};

/// Arrival process constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArrivalParams {
    /// Creation probability per step [-].
    pub p_step: f64,
    /// Main-road speed limit [m/s].
    pub speed_limit: f64,
    pub sf_mean: f64,
    pub sf_std: f64,
    pub sf_min: f64,
    pub sf_max: f64,
    /// 10^decimals, for rounding the speed factor.
    pub sf_scale: f64,
}

impl ArrivalParams {
    pub fn new(t: &Traffic, dt: f64) -> Self {
        Self {
            p_step: t.arrival_rate * dt,
            speed_limit: t.speed_limit,
            sf_mean: t.speed_factor_mean,
            sf_std: t.speed_factor_std,
            sf_min: t.speed_factor_min,
            sf_max: t.speed_factor_max,
            sf_scale: 10f64.powi(t.speed_factor_decimals as i32),
        }
    }

    /// Draw a speed factor: normal, re-drawn outside [min, max], rounded.
    /// After 1000 rejections (only for absurd configs) the mean is used.
    ///
    /// The normal comes from polynomial `log` and `cos`
    /// ([`box_muller_approx`]); the C library's (the reference,
    /// [`box_muller`]) are called only when the approximate draw lies so near
    /// a bound or a rounding boundary that its error could change the
    /// outcome, so the result is the reference's, bit for bit
    /// ([`draw_speed_factor_exact`](Self::draw_speed_factor_exact)).
    #[inline]
    pub fn draw_speed_factor(&self, rng: &mut Xoshiro256PlusPlus) -> f64 {
        let (lo, hi, scale) = (self.sf_min, self.sf_max, self.sf_scale);
        for _ in 0..1000 {
            let (u1, u2) = box_muller_uniforms(rng);
            let z = box_muller_approx(u1, u2);
            let f = self.sf_mean + self.sf_std * z;
            // |f − the reference's f| ≤ std·err·(|z| + 1) + a few ulp of f.
            let tol = 8.0 * BOX_MULLER_APPROX_ERR * (f.abs() + self.sf_std * (z.abs() + 1.0));
            let x = f * scale;
            if f + tol < lo || f - tol > hi {
                continue;
            }
            if f - tol >= lo && f + tol <= hi && x < 4e15 {
                // x ≥ 0 (lo > 0): truncation is floor; away from ½ the
                // reference's x rounds to the same integer.
                let k = (x + 0.5) as i64 as f64;
                if (x - k).abs() < 0.5 - tol * scale {
                    return k / scale;
                }
            }
            let f = self.sf_mean + self.sf_std * box_muller(u1, u2);
            if (lo..=hi).contains(&f) {
                return (f * scale).round() / scale;
            }
        }
        self.sf_mean
    }

    /// [`draw_speed_factor`](Self::draw_speed_factor) with the C library's
    /// `log` and `cos` throughout: the reference it is tested against.
    pub fn draw_speed_factor_exact(&self, rng: &mut Xoshiro256PlusPlus) -> f64 {
        for _ in 0..1000 {
            let f = self.sf_mean + self.sf_std * normal(rng);
            if (self.sf_min..=self.sf_max).contains(&f) {
                return (f * self.sf_scale).round() / self.sf_scale;
            }
        }
        self.sf_mean
    }

    /// One step of the creation process: `Some(speed_factor)` when a vehicle
    /// is created this step. Always consumes one uniform, plus the normals of
    /// a creation, so streams stay aligned across environments.
    #[inline]
    pub fn draw_creation(&self, rng: &mut Xoshiro256PlusPlus) -> Option<f64> {
        if uniform(rng) < self.p_step {
            Some(self.draw_speed_factor(rng))
        } else {
            None
        }
    }
}

/// FIFO queues of created, not yet inserted vehicles for a block of
/// environments, as columns (`n × cap`, ring per environment).
#[derive(Debug, Clone)]
pub struct Queues {
    cap: usize,
    v0: Vec<f64>,
    id: Vec<u32>,
    head: Vec<u32>,
    len: Vec<u32>,
    /// Arrivals dropped because the queue was full, per environment.
    pub dropped: Vec<u32>,
}

impl Queues {
    pub fn new(n: usize, cap: usize) -> Self {
        Self {
            cap,
            v0: vec![0.0; n * cap],
            id: vec![0; n * cap],
            head: vec![0; n],
            len: vec![0; n],
            dropped: vec![0; n],
        }
    }

    /// Bytes [`Queues::new`] allocates (v0 and id per slot; head, len, dropped).
    pub fn bytes_for(n: usize, cap: usize) -> u64 {
        (n as u64).saturating_mul(cap as u64 * (8 + 4) + 3 * 4)
    }

    /// Number of vehicles waiting in environment `e`.
    #[inline]
    pub fn len(&self, e: usize) -> usize {
        self.len[e] as usize
    }

    /// True when no environment has a waiting vehicle at index `e`.
    #[inline]
    pub fn is_empty(&self, e: usize) -> bool {
        self.len[e] == 0
    }

    /// Append a created vehicle (desired speed `v0`, identifier `id`).
    #[inline]
    pub fn push(&mut self, e: usize, v0: f64, id: u32) {
        let len = self.len[e] as usize;
        if len == self.cap {
            self.dropped[e] += 1;
            return;
        }
        let slot = e * self.cap + (self.head[e] as usize + len) % self.cap;
        self.v0[slot] = v0;
        self.id[slot] = id;
        self.len[e] += 1;
    }

    /// The head of the queue, if any: (v0, id).
    #[inline]
    pub fn front(&self, e: usize) -> Option<(f64, u32)> {
        (self.len[e] > 0).then(|| {
            let slot = e * self.cap + self.head[e] as usize;
            (self.v0[slot], self.id[slot])
        })
    }

    /// Hint the CPU to fetch the head of environment `e`'s queue.
    #[inline(always)]
    pub fn prefetch(&self, e: usize) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let slot = e * self.cap + self.head[e] as usize;
            // SAFETY: prefetch is only a hint; the slots lie inside the columns.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(self.v0[slot..].as_ptr() as *const i8);
                _mm_prefetch::<_MM_HINT_T0>(self.id[slot..].as_ptr() as *const i8);
            }
        }
    }

    /// Remove the head of the queue.
    #[inline]
    pub fn pop(&mut self, e: usize) {
        debug_assert!(self.len[e] > 0);
        self.head[e] = ((self.head[e] as usize + 1) % self.cap) as u32;
        self.len[e] -= 1;
    }

    /// Append every column to a snapshot.
    pub fn save_state<W: std::io::Write>(&self, w: &mut Writer<W>) {
        w.u64("queue.cap", self.cap as u64);
        w.f64s("queue.v0", &self.v0);
        w.u32s("queue.id", &self.id);
        w.u32s("queue.head", &self.head);
        w.u32s("queue.len", &self.len);
        w.u32s("queue.dropped", &self.dropped);
    }

    /// Read the columns written by [`save_state`](Self::save_state) of queues
    /// of the same shape (heads and lengths are checked against the capacity).
    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<()> {
        r.expect("queue.cap", self.cap as u64, "traffic.max_queue")?;
        r.f64s_into("queue.v0", &mut self.v0)?;
        r.u32s_into("queue.id", &mut self.id)?;
        r.u32s_into("queue.head", &mut self.head)?;
        r.u32s_into("queue.len", &mut self.len)?;
        r.u32s_into("queue.dropped", &mut self.dropped)?;
        let cap = self.cap;
        if (self.head.iter().zip(&self.len)).any(|(&h, &l)| h as usize >= cap || l as usize > cap) {
            return Err(r.error("queue head or length beyond the queue capacity"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Rng, SeedableRng};

    #[test]
    fn speed_factor_truncated_and_rounded() {
        let p = ArrivalParams::new(&Traffic::default(), 0.1);
        let mut g = Xoshiro256PlusPlus::seed_from_u64(3);
        let fs: Vec<f64> = (0..50_000).map(|_| p.draw_speed_factor(&mut g)).collect();
        assert!(fs.iter().all(|f| (0.85..=1.15).contains(f)));
        assert!(fs
            .iter()
            .all(|f| ((f * 1e4).round() - f * 1e4).abs() < 1e-6));
        let mean = fs.iter().sum::<f64>() / fs.len() as f64;
        assert!((mean - 1.0).abs() < 0.003, "{mean}");
        // Re-drawing (not clipping): no mass piles up at the bounds.
        let at_bounds = fs.iter().filter(|&&f| f == 0.85 || f == 1.15).count();
        assert!(at_bounds < 50, "{at_bounds}");
    }

    /// The fast draw gives the reference's bits: the same stream through
    /// both, for the default parameters and for ones whose bounds and
    /// rounding grid are hit far more often (wide std, few and many decimals).
    #[test]
    fn fast_speed_factor_equals_the_reference() {
        let cases = [
            (1.0, 0.1, 0.85, 1.15, 4),
            (1.0, 0.5, 0.9, 1.1, 2),
            (1.2, 0.3, 0.5, 2.0, 0),
        ];
        let cases = cases
            .into_iter()
            .chain([(1.0, 0.1, 0.85, 1.15, 12), (3.0, 0.0, 1.0, 5.0, 4)]);
        for (mean, std, min, max, decimals) in cases {
            let t = Traffic {
                speed_factor_mean: mean,
                speed_factor_std: std,
                speed_factor_min: min,
                speed_factor_max: max,
                speed_factor_decimals: decimals,
                ..Traffic::default()
            };
            let p = ArrivalParams::new(&t, 0.1);
            let mut a = Xoshiro256PlusPlus::seed_from_u64(5 + decimals as u64);
            let mut b = a.clone();
            for k in 0..300_000 {
                let (f, r) = (
                    p.draw_speed_factor(&mut a),
                    p.draw_speed_factor_exact(&mut b),
                );
                assert_eq!(f.to_bits(), r.to_bits(), "draw {k} of {t:?}: {f} vs {r}");
            }
            assert_eq!(a.next_u64(), b.next_u64(), "streams diverged");
        }
    }

    #[test]
    fn creation_rate() {
        let p = ArrivalParams::new(&Traffic::default(), 0.1);
        let mut g = Xoshiro256PlusPlus::seed_from_u64(4);
        let n = 200_000;
        let k = (0..n).filter(|_| p.draw_creation(&mut g).is_some()).count();
        assert!(((k as f64 / n as f64) - 0.05).abs() < 0.002);
    }

    #[test]
    fn queue_is_fifo_and_bounded() {
        let mut q = Queues::new(2, 3);
        for i in 0..5 {
            q.push(1, i as f64, i);
        }
        assert_eq!(q.len(1), 3);
        assert_eq!(q.dropped[1], 2);
        assert!(q.is_empty(0));
        assert_eq!(q.front(1), Some((0.0, 0)));
        q.pop(1);
        q.push(1, 9.0, 9);
        let mut out = vec![];
        while let Some((_, id)) = q.front(1) {
            out.push(id);
            q.pop(1);
        }
        assert_eq!(out, vec![1, 2, 9]);
    }
}
