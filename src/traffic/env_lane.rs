//! One environment's lane as one traffic step sees it (docs/MODEL.md §2 steps
//! 1–5): its column windows borrowed from the block (`lane::TrafficBlock`),
//! the IDM pass over them (`kernel::step_lane`), removal at the road end,
//! creation into the queue and SUMO's insertion check. A merge step borrows
//! one per step; the inter-episode buffer and the warm-up borrow one for all
//! their steps (`TrafficBlock::run_quiet`).

use super::arrivals::Queues;
use super::idm::inv_speed;
use super::kernel::{step_lane, LaneCols, W};
use super::lane::{ExtraLeader, Road, COLS};

/// One environment's columns, each its whole window of `stride` slots
/// (`len` vehicles front first, then padding), its counters and the block's
/// queues: what one traffic step reads and writes.
pub(super) struct EnvLane<'a> {
    pub(super) e: usize,
    pub(super) cap: usize,
    pub(super) d: &'a mut [f64],
    pub(super) v: &'a mut [f64],
    pub(super) v0: &'a mut [f64],
    pub(super) inv_v0: &'a mut [f64],
    pub(super) a: &'a mut [f64],
    pub(super) stride: usize,
    /// The block's identifier column and counters, indexed by `e` only
    /// when used (most steps neither create, insert nor remove).
    pub(super) id: &'a mut [u32],
    pub(super) len: &'a mut u32,
    pub(super) next_id: &'a mut [u32],
    pub(super) full: &'a mut [u32],
    pub(super) queue: &'a mut Queues,
}

impl EnvLane<'_> {
    /// One traffic step (docs/MODEL.md §2 steps 1–5; [`super::TrafficBlock::step_env`]).
    #[inline(always)]
    pub(super) fn step(
        &mut self,
        road: &Road,
        ms: &[ExtraLeader],
        created: Option<f64>,
        accel: bool,
    ) -> bool {
        let n = *self.len as usize;
        if n > 0 {
            // n ≤ cap and cap + W ≤ stride: the windows hold n + W slots.
            let m = n + W;
            let cols = LaneCols {
                d: &mut self.d[..m],
                v: &mut self.v[..m],
                a: &mut self.a[..m],
                v0: &self.v0[..m],
                inv_v0: &self.inv_v0[..m],
            };
            let (c, j) = (&road.idm, &road.junction);
            step_lane(c, road.isa(), road.length, j, cols, n, ms, accel);
            // Removal at the front (front past the road end).
            let gone = self.d[..n]
                .iter()
                .take_while(|&&di| di > road.remove_d)
                .count();
            if gone > 0 {
                let cols = [
                    &mut *self.d,
                    &mut *self.v,
                    &mut *self.v0,
                    &mut *self.inv_v0,
                    &mut *self.a,
                ];
                let s = self.e * self.stride;
                remove_front(cols, &mut self.id[s..s + n], n, gone);
                *self.len -= gone as u32;
            }
        }
        if let Some(f) = created {
            let id = self.next_id[self.e];
            self.next_id[self.e] += 1;
            self.queue.push(self.e, road.arrivals.speed_limit * f, id);
        }
        self.try_insert(road)
    }

    /// Insert the head of the queue if SUMO's check passes.
    #[inline(always)]
    fn try_insert(&mut self, road: &Road) -> bool {
        let Some((v0, id)) = self.queue.front(self.e) else {
            return false;
        };
        let len = *self.len as usize;
        if len == self.cap {
            self.full[self.e] += 1;
            return false;
        }
        if len > 0 {
            let gap = self.d[len - 1] - road.length - road.insert_d - road.idm.min_gap;
            if gap < road.idm.insertion_gap(v0, self.v[len - 1]) {
                return false;
            }
        }
        self.d[len] = road.insert_d;
        self.v[len] = v0;
        self.v0[len] = v0;
        self.inv_v0[len] = inv_speed(v0);
        self.a[len] = 0.0;
        self.id[self.e * self.stride + len] = id;
        *self.len += 1;
        self.queue.pop(self.e);
        true
    }
}

/// Drop the first `gone` of `n` vehicles of one environment's columns (shift
/// the short columns; rare, and out of line, so that the step keeps its
/// columns in registers).
#[cold]
#[inline(never)]
fn remove_front(cols: [&mut [f64]; COLS], id: &mut [u32], n: usize, gone: usize) {
    for col in cols {
        col.copy_within(gone..n, 0);
    }
    id.copy_within(gone..n, 0);
}
