//! Replay buffer of SAC (docs/MODEL.md §7: capacity 1 000 000), as CleanRL's
//! `ReplayBuffer`: a ring of preallocated columns `obs`, `act`, `rew`,
//! `next_obs` and `term` (1 = terminated: no bootstrap). Truncation is NOT
//! stored as done: the learner bootstraps through a time limit from the true
//! final observation (`VecEnv::final_observations`), never through a
//! termination (terminated and truncated kept apart end to end: docs/DESIGN.md). Sampling draws uniform indices from the
//! buffer's own seeded stream into a preallocated [`Sample`] workspace; no
//! allocation after construction. For resume, the filled rows and the ring
//! position are saved and restored as raw f32 (a [`crate::snapshot`]); the
//! sampling stream travels in the checkpoint.

use crate::error::Result;
use crate::rng::{purpose_stream, Rng, Xoshiro256PlusPlus};
use crate::snapshot::{Reader, Writer};
use crate::vecenv::VecEnv;

/// A sampled minibatch, `n` rows of each column (row-major), reused.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub n: usize,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub rew: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// 1 where terminated (no bootstrap), else 0.
    pub term: Vec<f32>,
    /// Ring indices of the rows.
    pub idx: Vec<usize>,
}

impl Sample {
    /// A zeroed batch of `n` rows.
    pub fn zeros(n: usize, obs_dim: usize, act_dim: usize) -> Self {
        Self {
            n,
            obs: vec![0.0; n * obs_dim],
            act: vec![0.0; n * act_dim],
            rew: vec![0.0; n],
            next_obs: vec![0.0; n * obs_dim],
            term: vec![0.0; n],
            idx: vec![0; n],
        }
    }
}

/// Ring buffer of transitions.
pub struct Replay {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    len: usize,
    pos: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    term: Vec<f32>,
    rng: Xoshiro256PlusPlus,
    /// The last sampled batch.
    pub batch: Sample,
    /// The next batch, when drawn ahead ([`Replay::batch_and_next`]).
    spare: Sample,
}

/// Draws the next batch into the replay's spare buffer while the current
/// one is read (see [`Replay::batch_and_next`]).
pub struct NextBatch<'a> {
    cols: Cols<'a>,
    rng: &'a mut Xoshiro256PlusPlus,
    out: &'a mut Sample,
}

impl NextBatch<'_> {
    /// Draw it (the same rows and stream order as [`Replay::sample`]).
    pub fn draw(self) {
        self.cols.gather(self.rng, self.out);
    }
}

/// The stored columns, read-only.
struct Cols<'a> {
    od: usize,
    ad: usize,
    len: usize,
    obs: &'a [f32],
    act: &'a [f32],
    rew: &'a [f32],
    next_obs: &'a [f32],
    term: &'a [f32],
}

impl Cols<'_> {
    /// Draw `b.n` uniform indices (with replacement) and gather their rows.
    ///
    /// The indices are drawn first (the same stream order as one row at a
    /// time), then the rows are copied while the rows [`AHEAD`] further on
    /// are prefetched: the rows are random in a buffer far larger than the
    /// caches, and this keeps many misses in flight instead of a few.
    fn gather(&self, rng: &mut Xoshiro256PlusPlus, b: &mut Sample) {
        assert!(self.len > 0, "sampling an empty replay buffer");
        for i in b.idx[..b.n].iter_mut() {
            // Lemire's multiply-shift: uniform in [0, len).
            *i = ((rng.next_u64() as u128 * self.len as u128) >> 64) as usize;
        }
        match (self.od, self.ad) {
            (12, 2) => self.copy_rows::<12, 2>(b),
            (11, 2) => self.copy_rows::<11, 2>(b),
            (11, 1) => self.copy_rows::<11, 1>(b),
            (12, 1) => self.copy_rows::<12, 1>(b),
            _ => self.copy_rows_of(b, self.od, self.ad),
        }
    }

    /// [`Cols::copy_rows_of`] for compile-time widths (inline copies).
    fn copy_rows<const OD: usize, const AD: usize>(&self, b: &mut Sample) {
        self.copy_rows_of(b, OD, AD)
    }

    /// Copy the rows of `b.idx` (widths `od`, `ad`: the columns' own),
    /// prefetching [`AHEAD`] rows on.
    #[inline(always)]
    fn copy_rows_of(&self, b: &mut Sample, od: usize, ad: usize) {
        for r in 0..AHEAD.min(b.n) {
            self.prefetch(b.idx[r]);
        }
        for r in 0..b.n {
            if r + AHEAD < b.n {
                self.prefetch(b.idx[r + AHEAD]);
            }
            let i = b.idx[r];
            b.obs[r * od..(r + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            b.next_obs[r * od..(r + 1) * od].copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            b.act[r * ad..(r + 1) * ad].copy_from_slice(&self.act[i * ad..(i + 1) * ad]);
            b.rew[r] = self.rew[i];
            b.term[r] = self.term[i];
        }
    }

    /// Ask for the cache lines of row `i` (a hint; no effect on results).
    #[inline(always)]
    fn prefetch(&self, i: usize) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T1};
            let (od, ad) = (self.od, self.ad);
            let line = |c: &[f32], at: usize| {
                // SAFETY: `at` is inside `c` (a row of a stored index);
                // a prefetch never faults and changes no state.
                unsafe { _mm_prefetch::<_MM_HINT_T1>(c.as_ptr().add(at) as *const i8) }
            };
            line(self.obs, i * od);
            line(self.obs, i * od + od - 1);
            line(self.next_obs, i * od);
            line(self.next_obs, i * od + od - 1);
            line(self.act, i * ad + ad - 1);
            line(self.rew, i);
            line(self.term, i);
        }
    }
}

/// Rows prefetched ahead of the one being copied.
const AHEAD: usize = 32;

impl Replay {
    /// Buffer of `capacity` transitions sampling `batch_size` rows from a
    /// stream derived from `seed`.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        capacity: usize,
        batch_size: usize,
        seed: u64,
    ) -> Self {
        assert!(capacity > 0 && batch_size > 0);
        Self {
            obs_dim,
            act_dim,
            capacity,
            len: 0,
            pos: 0,
            obs: crate::mem::zeroed_f32(capacity * obs_dim),
            act: crate::mem::zeroed_f32(capacity * act_dim),
            rew: crate::mem::zeroed_f32(capacity),
            next_obs: crate::mem::zeroed_f32(capacity * obs_dim),
            term: crate::mem::zeroed_f32(capacity),
            rng: purpose_stream(seed, crate::rng::tag::REPLAY),
            batch: Sample::zeros(batch_size, obs_dim, act_dim),
            spare: Sample::zeros(batch_size, obs_dim, act_dim),
        }
    }

    /// Bytes [`Replay::new`] allocates: the columns (obs, next_obs, act,
    /// rew, term: `4·(2·obs + act + 2)` bytes per row of `capacity`) and two
    /// sampled batches (the memory check, `crate::mem::ensure_fits`).
    pub fn bytes_for(obs_dim: usize, act_dim: usize, capacity: usize, batch_size: usize) -> u64 {
        let row = (2 * obs_dim + act_dim + 2) as u64 * 4;
        let sample = batch_size as u64 * (row + std::mem::size_of::<usize>() as u64);
        (capacity as u64)
            .saturating_mul(row)
            .saturating_add(2 * sample)
    }

    /// Transitions stored (≤ capacity).
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Capacity in transitions.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    /// Observation width.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    /// Action width.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }
    /// The sampling stream (saved in resume state).
    pub fn rng(&self) -> &Xoshiro256PlusPlus {
        &self.rng
    }
    /// Replace the sampling stream (resume).
    pub fn set_rng(&mut self, rng: Xoshiro256PlusPlus) {
        self.rng = rng;
    }

    /// Append `n` rows: `obs`, `next_obs` `[n, obs_dim]`, `act [n, act_dim]`,
    /// `rew [n]`, `terminated [n]` (1 = terminated). The oldest rows are
    /// overwritten once the ring is full.
    pub fn push_batch(
        &mut self,
        obs: &[f32],
        act: &[f32],
        rew: &[f32],
        next_obs: &[f32],
        terminated: &[u8],
    ) {
        let n = rew.len();
        let (od, ad) = (self.obs_dim, self.act_dim);
        assert!(
            obs.len() == n * od
                && next_obs.len() == n * od
                && act.len() == n * ad
                && terminated.len() == n
        );
        for r in 0..n {
            let p = self.pos;
            self.obs[p * od..(p + 1) * od].copy_from_slice(&obs[r * od..(r + 1) * od]);
            self.next_obs[p * od..(p + 1) * od].copy_from_slice(&next_obs[r * od..(r + 1) * od]);
            self.act[p * ad..(p + 1) * ad].copy_from_slice(&act[r * ad..(r + 1) * ad]);
            self.rew[p] = rew[r];
            self.term[p] = (terminated[r] != 0) as u8 as f32;
            self.pos = (p + 1) % self.capacity;
        }
        self.len = (self.len + n).min(self.capacity);
    }

    /// Append the transitions of the step just taken by `env`, given the
    /// observations `obs` and actions `act` that produced it.
    pub fn push_env<E: VecEnv + ?Sized>(&mut self, obs: &[f32], act: &[f32], env: &E) {
        self.push_batch(
            obs,
            act,
            env.rewards(),
            env.final_observations(),
            env.terminated(),
        );
    }

    /// Append the shape, the ring position and the filled rows (`len` of
    /// each column, raw f32) to a snapshot.
    pub fn save_state<W: std::io::Write>(&self, w: &mut Writer<W>) {
        let (n, od, ad) = (self.len, self.obs_dim, self.act_dim);
        w.u64("replay.obs_dim", od as u64);
        w.u64("replay.act_dim", ad as u64);
        w.u64("replay.capacity", self.capacity as u64);
        w.u64("replay.len", n as u64);
        w.u64("replay.pos", self.pos as u64);
        w.f32s("replay.obs", &self.obs[..n * od]);
        w.f32s("replay.act", &self.act[..n * ad]);
        w.f32s("replay.rew", &self.rew[..n]);
        w.f32s("replay.next_obs", &self.next_obs[..n * od]);
        w.f32s("replay.term", &self.term[..n]);
    }

    /// Restore what [`save_state`](Self::save_state) wrote, into a buffer of
    /// the same widths and capacity that holds nothing yet. On error the
    /// buffer's rows are unspecified (it still counts as empty).
    pub fn load_state(&mut self, r: &mut Reader<'_>) -> Result<()> {
        let (od, ad, cap) = (self.obs_dim, self.act_dim, self.capacity);
        r.expect("replay.obs_dim", od as u64, "observation width")?;
        r.expect("replay.act_dim", ad as u64, "action width")?;
        r.expect("replay.capacity", cap as u64, "sac.buffer_size")?;
        let (n, pos) = (r.u64("replay.len")?, r.u64("replay.pos")?);
        let ok = n <= cap as u64 && pos < cap as u64 && (n == cap as u64 || pos == n);
        if !ok {
            return Err(r.error(format!(
                "replay length {n} / position {pos} impossible for capacity {cap}"
            )));
        }
        let n = n as usize;
        self.len = 0;
        r.f32s_into("replay.obs", &mut self.obs[..n * od])?;
        r.f32s_into("replay.act", &mut self.act[..n * ad])?;
        r.f32s_into("replay.rew", &mut self.rew[..n])?;
        r.f32s_into("replay.next_obs", &mut self.next_obs[..n * od])?;
        r.f32s_into("replay.term", &mut self.term[..n])?;
        (self.len, self.pos) = (n, pos as usize);
        Ok(())
    }

    /// Draw `batch.n` uniform indices (with replacement) and gather their
    /// rows into `self.batch`.
    pub fn sample(&mut self) -> &Sample {
        let (_, next) = self.batch_and_next();
        next.draw();
        self.take_next();
        &self.batch
    }

    /// The last sampled batch, and the draw of the next one into a spare
    /// buffer (to run during an update on this one); [`Self::take_next`]
    /// then makes the drawn batch the current one. The buffer must not
    /// change in between, or the next batch would not be the one
    /// [`Self::sample`] draws after the change.
    pub fn batch_and_next(&mut self) -> (&Sample, NextBatch<'_>) {
        let cols = Cols {
            od: self.obs_dim,
            ad: self.act_dim,
            len: self.len,
            obs: &self.obs,
            act: &self.act,
            rew: &self.rew,
            next_obs: &self.next_obs,
            term: &self.term,
        };
        let next = NextBatch {
            cols,
            rng: &mut self.rng,
            out: &mut self.spare,
        };
        (&self.batch, next)
    }

    /// Make the batch drawn by [`NextBatch::draw`] the current one.
    pub fn take_next(&mut self) {
        std::mem::swap(&mut self.batch, &mut self.spare);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn termination_masks_bootstrap_truncation_does_not() {
        let mut rb = Replay::new(1, 1, 8, 4, 0);
        // Row 0 terminated, row 1 truncated (stored like a normal step, with
        // its true final observation), row 2 ordinary.
        rb.push_batch(
            &[0.0, 1.0, 2.0],
            &[0.1, 0.2, 0.3],
            &[1.0, 2.0, 3.0],
            &[10.0, 11.0, 12.0],
            &[1, 0, 0],
        );
        assert_eq!(rb.term[..3], [1.0, 0.0, 0.0]);
        assert_eq!(rb.next_obs[..3], [10.0, 11.0, 12.0]);
        let s = rb.sample().clone();
        for r in 0..4 {
            let i = s.idx[r];
            assert_eq!(s.obs[r], i as f32);
            assert_eq!(s.next_obs[r], 10.0 + i as f32);
            assert_eq!(s.term[r], (i == 0) as u8 as f32);
        }
    }

    #[test]
    fn ring_wraps_around() {
        let mut rb = Replay::new(1, 1, 5, 3, 0);
        for k in 0..4 {
            let o = [2.0 * k as f32, 2.0 * k as f32 + 1.0];
            rb.push_batch(&o, &o, &o, &o, &[0, 0]);
        }
        // 8 rows pushed into 5 slots: rows 3..8 remain, row 5,6,7 at slots 0,1,2.
        assert_eq!(rb.len(), 5);
        assert_eq!(rb.obs, vec![5.0, 6.0, 7.0, 3.0, 4.0]);
        assert_eq!(rb.pos, 3);
    }

    #[test]
    fn state_round_trips_filled_rows_and_position() {
        for pushes in [2, 4] {
            let mut rb = Replay::new(2, 1, 5, 3, 0);
            for k in 0..pushes {
                let o = [k as f32 + 0.1, -(k as f32), 1.0 / 3.0, 7.5];
                rb.push_batch(&o, &o[..2], &o[..2], &o, &[1, 0]);
            }
            let mut w = Writer::bytes();
            rb.save_state(&mut w);
            let bytes = w.into_bytes();
            let mut back = Replay::new(2, 1, 5, 3, 0);
            back.load_state(&mut Reader::new(&bytes, "mem")).unwrap();
            assert_eq!((back.len, back.pos), (rb.len, rb.pos));
            assert_eq!(
                (&back.obs, &back.act, &back.rew, &back.next_obs, &back.term),
                (&rb.obs, &rb.act, &rb.rew, &rb.next_obs, &rb.term)
            );
            // Only the filled rows are stored.
            let rows = rb.len() * (2 * 2 + 1 + 1 + 1) * 4;
            assert!(bytes.len() < rows + 400, "{} bytes", bytes.len());
            let mut other = Replay::new(2, 1, 6, 3, 0);
            let err = other
                .load_state(&mut Reader::new(&bytes, "mem"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("sac.buffer_size = 5") && err.contains("= 6"),
                "{err}"
            );
        }
    }

    #[test]
    fn sampling_is_deterministic_per_seed() {
        let fill = |seed| {
            let mut rb = Replay::new(2, 1, 100, 16, seed);
            let o: Vec<f32> = (0..100).map(|x| x as f32).collect();
            rb.push_batch(&o, &o[..50], &o[..50], &o, &[0; 50]);
            (rb.sample().idx.clone(), rb.sample().idx.clone())
        };
        assert_eq!(fill(1), fill(1));
        assert_ne!(fill(1), fill(2));
        let (a, b) = fill(1);
        assert_ne!(a, b);
        assert!(a.iter().chain(&b).all(|&i| i < 50));
    }

    /// Every width, the compile-time ones of the real observations and
    /// actions and others, gathers exactly the stored rows of the drawn
    /// indices, from the same stream (the index draw does not depend on the
    /// widths).
    #[test]
    fn gathered_rows_are_the_stored_rows() {
        let mut idx = Vec::new();
        for (od, ad) in [(12, 2), (11, 2), (11, 1), (12, 1), (3, 2), (1, 1)] {
            let (cap, n) = (300, 40);
            let mut rb = Replay::new(od, ad, cap, n, 5);
            let val = |col: u32, row: usize, k: usize| {
                (col * 1_000_000 + row as u32 * 100 + k as u32) as f32
            };
            // 250 rows into 300 slots, pushed in batches of 50.
            for b in 0..5 {
                let rows = b * 50..(b + 1) * 50;
                let col = |c: u32, w: usize| -> Vec<f32> {
                    rows.clone()
                        .flat_map(|r| (0..w).map(move |k| val(c, r, k)))
                        .collect()
                };
                let term: Vec<u8> = rows.clone().map(|r| r.is_multiple_of(3) as u8).collect();
                rb.push_batch(&col(1, od), &col(2, ad), &col(3, 1), &col(4, od), &term);
            }
            for _ in 0..3 {
                let s = rb.sample().clone();
                for r in 0..n {
                    let i = s.idx[r];
                    assert!(i < 250);
                    for k in 0..od {
                        assert_eq!(s.obs[r * od + k], val(1, i, k), "{od} {ad}");
                        assert_eq!(s.next_obs[r * od + k], val(4, i, k), "{od} {ad}");
                    }
                    for k in 0..ad {
                        assert_eq!(s.act[r * ad + k], val(2, i, k), "{od} {ad}");
                    }
                    assert_eq!(s.rew[r], val(3, i, 0));
                    assert_eq!(s.term[r], i.is_multiple_of(3) as u8 as f32);
                }
                idx.push(s.idx);
            }
        }
        // Same seed, same length: the same indices whatever the widths.
        assert!(idx.chunks(3).all(|c| c == &idx[..3]));
    }
}
