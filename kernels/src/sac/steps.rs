//! The parameter steps of the fused SAC update (docs/MODEL.md §7; Adam as in
//! [`crate::adam`], polyak as in [`crate::polyak`]) as tasks of the update's
//! phases: piece gradients reduced in piece order, Adam, and the refresh of
//! the transposed copies the forward passes read. Every step is elementwise
//! (or an exact copy), so cutting it by critic or by layer gives the same
//! bits as one pass over the whole vector.

use super::workspace::Piece;
use super::PIECES;
use crate::adam::{adam_step, AdamParams};
use crate::dense::transpose;
use crate::mlp::Mlp;
use std::marker::PhantomData;
use std::ops::Range;

/// `out = Σ_p parts[p]` in piece order.
fn reduce<'a>(parts: impl Iterator<Item = &'a [f32]>, out: &mut [f32]) {
    for (p, part) in parts.enumerate() {
        if p == 0 {
            out.copy_from_slice(part);
        } else {
            crate::polyak::add_assign(out, part);
        }
    }
}

/// `grad = Σ_p` critic `k`'s partial gradients.
pub(super) fn reduce_critic(pieces: &[Piece], k: usize, grad: &mut [f32]) {
    let gs: [_; PIECES] = std::array::from_fn(|p| pieces[p].q[k].read().unwrap());
    reduce(gs.iter().map(|g| &g.g[..]), grad);
}

/// `grad[r] = Σ_p` the actor's partial gradients over parameter range `r`
/// (`grad` is that range).
pub(super) fn reduce_actor(pieces: &[Piece], r: Range<usize>, grad: &mut [f32]) {
    let gs: [_; PIECES] = std::array::from_fn(|p| pieces[p].main.read().unwrap());
    reduce(gs.iter().map(|g| &g.ga[r.clone()]), grad);
}

/// A parameter-sized slice that the tasks of one phase read whole and the
/// tasks of a later phase write in disjoint layer ranges (the actor's
/// parameters, moments, gradient and transposed copy in the update).
pub(super) struct PhaseSlice<'a> {
    ptr: *mut f32,
    len: usize,
    _borrow: PhantomData<&'a mut [f32]>,
}

// SAFETY: a PhaseSlice is an exclusive borrow handed to the tasks of the
// update's phases; the rules of `get` and `range_mut` keep reads and writes
// of one element in different phases, which the team orders.
unsafe impl Sync for PhaseSlice<'_> {}

impl<'a> PhaseSlice<'a> {
    pub(super) fn new(x: &'a mut [f32]) -> Self {
        Self {
            ptr: x.as_mut_ptr(),
            len: x.len(),
            _borrow: PhantomData,
        }
    }

    /// The whole slice.
    ///
    /// # Safety
    /// No task of the current phase may write any part of it.
    pub(super) unsafe fn get(&self) -> &[f32] {
        std::slice::from_raw_parts(self.ptr, self.len)
    }

    /// Elements `r`, for writing.
    ///
    /// # Safety
    /// No other task of the current phase may read or write `r`, nor read
    /// the whole slice.
    #[allow(clippy::mut_from_ref)]
    pub(super) unsafe fn range_mut(&self, r: Range<usize>) -> &mut [f32] {
        assert!(r.start <= r.end && r.end <= self.len);
        std::slice::from_raw_parts_mut(self.ptr.add(r.start), r.len())
    }
}

/// The actor's parameters, Adam moments, gradient and transposed copy.
pub(super) struct ActorStep<'a> {
    pub(super) p: PhaseSlice<'a>,
    pub(super) m: PhaseSlice<'a>,
    pub(super) v: PhaseSlice<'a>,
    pub(super) g: PhaseSlice<'a>,
    pub(super) t: PhaseSlice<'a>,
}

/// Layers of the actor each task of the actor-step phase takes: the hidden
/// layer (4096 + 64 parameters) alone, the input and head layers together.
pub(super) const ACTOR_STEP_TASKS: [&[usize]; 2] = [&[1], &[0, 2]];

/// Reduce, Adam and transposed copy of the actor's `layers`.
///
/// # Safety
/// No other task of the current phase may touch these layers of `a`, and
/// none may read `a` whole.
pub(super) unsafe fn actor_step(
    adam: &AdamParams,
    t: u64,
    net: Mlp,
    layers: &[usize],
    pieces: &[Piece],
    a: &ActorStep,
) {
    for &l in layers {
        let r = net.w(l).start..net.b(l).end;
        let g = a.g.range_mut(r.clone());
        reduce_actor(pieces, r.clone(), g);
        let p = a.p.range_mut(r.clone());
        adam_step(adam, t, p, g, a.m.range_mut(r.clone()), a.v.range_mut(r));
        let (i, o) = net.layer(l);
        let w = net.w(l).len();
        transpose(&p[..w], o, i, a.t.range_mut(net.w(l)));
        a.t.range_mut(net.b(l)).copy_from_slice(&p[w..]);
    }
}
