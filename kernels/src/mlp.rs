//! A 3-layer ReLU MLP `inp → hidden → hidden → out` over flat `f32`
//! parameters (docs/MODEL.md §7: actor and critics are 2×64 ReLU nets): layout,
//! forward pass with fused bias + ReLU, and backward pass giving parameter
//! and input gradients, all as calls of [`gemm`](crate::dense::gemm).
//!
//! A hidden unit that is zero on every row of the call (a ReLU unit dead on
//! the piece: late in training 8–17 of 64 in the first layer and 10–37 in
//! the second, per 64-row piece) makes a column of the activations and of
//! the masked gradient ±0. The 64 × 64 products leave those out
//! ([`gemm_sparse`]): the forward's second layer its steps along k, the
//! weight gradients their rows, the input gradient of the second layer its
//! steps. The sums of the other terms are formed as before, so the results
//! are the dense products' bit for bit (tested).
//!
//! [`mlp_backward_rows`] back-propagates a selection of a forward pass's
//! rows (the actor's loss routes each row to one critic) and reads their
//! activations in place rather than gathered into a copy.

use crate::dense::{
    col_sums, gemm_sparse, live_cols, relu_backward, relu_backward_col_sums, relu_backward_rows,
    skips_dead, transpose, Init, Strided,
};
use std::ops::Range;

/// Layout of a 3-layer MLP `inp → hidden → hidden → out` in one flat slice:
/// `[W0 [h, inp], b0 [h], W1 [h, h], b1 [h], W2 [out, h], b2 [out]]`
/// (candle `Linear` order: weight `[out, in]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Mlp {
    pub inp: usize,
    pub hidden: usize,
    pub out: usize,
}

impl Mlp {
    /// `(in, out)` of layer `l` (0, 1, 2).
    pub fn layer(&self, l: usize) -> (usize, usize) {
        match l {
            0 => (self.inp, self.hidden),
            1 => (self.hidden, self.hidden),
            _ => (self.hidden, self.out),
        }
    }
    fn start(&self, l: usize) -> usize {
        (0..l).map(|i| self.layer(i)).map(|(a, b)| a * b + b).sum()
    }
    /// Range of layer `l`'s weight `[out, in]`.
    pub fn w(&self, l: usize) -> Range<usize> {
        let (i, o) = self.layer(l);
        let s = self.start(l);
        s..s + i * o
    }
    /// Range of layer `l`'s bias `[out]`.
    pub fn b(&self, l: usize) -> Range<usize> {
        let (i, o) = self.layer(l);
        let s = self.start(l) + i * o;
        s..s + o
    }
    /// Total number of parameters.
    pub fn len(&self) -> usize {
        self.start(3)
    }
    /// Always false (an MLP has parameters).
    pub fn is_empty(&self) -> bool {
        false
    }
    /// `dst` = `src` with every weight transposed to `[in, out]` (biases copied).
    pub fn transposed(&self, src: &[f32], dst: &mut [f32]) {
        for l in 0..3 {
            let (i, o) = self.layer(l);
            transpose(&src[self.w(l)], o, i, &mut dst[self.w(l)]);
            dst[self.b(l)].copy_from_slice(&src[self.b(l)]);
        }
    }
}

/// The widest hidden layer whose dead units are left out (wider layers are
/// computed whole).
pub const MAX_HIDDEN_LIVE: usize = 256;

/// The hidden units of a forward pass that are not ±0 on every row of it,
/// per hidden layer, as the lists of [`gemm_sparse`]: recorded by
/// [`mlp_forward_live`], read by [`mlp_backward`] (also valid for a subset
/// of the rows: a unit dead on all rows is dead on any of them).
#[derive(Clone)]
pub struct LiveUnits {
    idx: [[u32; MAX_HIDDEN_LIVE]; 2],
    /// Per layer: how many units are live, `None` when all are (or the
    /// layer was not scanned), so that nothing is left out.
    n: [Option<usize>; 2],
}

impl Default for LiveUnits {
    fn default() -> Self {
        Self {
            idx: [[0; MAX_HIDDEN_LIVE]; 2],
            n: [None; 2],
        }
    }
}

impl LiveUnits {
    /// Record the live units of hidden layer `i` from its activations
    /// `h [rows, hidden]`; with `sparse` false (or a layer too wide, or a
    /// CPU whose kernels would not skip them), all.
    fn scan(&mut self, i: usize, h: &[f32], rows: usize, hidden: usize, sparse: bool) {
        self.n[i] = (sparse && hidden <= MAX_HIDDEN_LIVE && skips_dead())
            .then(|| live_cols(h, rows, hidden, &mut self.idx[i]))
            .filter(|&n| n < hidden);
    }
    /// The list of layer `i`'s live units, `None` when all are.
    fn list(&self, i: usize) -> Option<&[u32]> {
        self.n[i].map(|n| &self.idx[i][..n])
    }
}

/// Forward pass of an MLP over `rows` rows of `x [rows, inp]`, from
/// transposed parameters `pt`; hidden activations to `h0`, `h1`, output to `out`.
pub fn mlp_forward(
    l: Mlp,
    pt: &[f32],
    x: &[f32],
    rows: usize,
    h0: &mut [f32],
    h1: &mut [f32],
    out: &mut [f32],
) {
    let mut live = LiveUnits::default();
    mlp_forward_with(l, pt, x, rows, h0, h1, out, &mut live, false, true)
}

/// [`mlp_forward`] that also records the live units of both hidden layers
/// into `live`, for the [`mlp_backward`] that follows.
#[allow(clippy::too_many_arguments)]
pub fn mlp_forward_live(
    l: Mlp,
    pt: &[f32],
    x: &[f32],
    rows: usize,
    h0: &mut [f32],
    h1: &mut [f32],
    out: &mut [f32],
    live: &mut LiveUnits,
) {
    mlp_forward_with(l, pt, x, rows, h0, h1, out, live, true, true)
}

/// [`mlp_forward`]; the second layer's units scanned into `live` with
/// `scan1`; with `sparse` false every product is dense (for tests).
#[allow(clippy::too_many_arguments)]
pub(crate) fn mlp_forward_with(
    l: Mlp,
    pt: &[f32],
    x: &[f32],
    rows: usize,
    h0: &mut [f32],
    h1: &mut [f32],
    out: &mut [f32],
    live: &mut LiveUnits,
    scan1: bool,
    sparse: bool,
) {
    let h = l.hidden;
    let layer = |i: usize, src: &[f32], dst: &mut [f32], relu: bool, ks: Option<&[u32]>| {
        let (fi, fo) = l.layer(i);
        let a = Strided {
            data: src,
            rs: fi,
            cs: 1,
        };
        gemm_sparse(
            rows,
            fo,
            fi,
            a,
            &pt[l.w(i)],
            fo,
            dst,
            fo,
            Init::Bias(&pt[l.b(i)]),
            relu,
            None,
            ks,
        );
    };
    layer(0, x, h0, true, None);
    live.scan(0, h0, rows, h, sparse);
    layer(1, &h0[..rows * h], h1, true, live.list(0));
    live.scan(1, h1, rows, h, sparse && scan1);
    layer(2, &h1[..rows * h], out, false, None);
}

/// Backward pass of an MLP given `dout [rows, out]`; parameter gradients
/// into `grads` (same layout as the parameters) when given, input gradient
/// into `dx [rows, inp]` when given. `p` are the (untransposed) parameters;
/// `live` the live units of the forward pass that gave `h0`, `h1` (of these
/// rows or of more), or `None` to find them here.
#[allow(clippy::too_many_arguments)]
pub fn mlp_backward(
    l: Mlp,
    p: &[f32],
    x: &[f32],
    rows: usize,
    h0: &[f32],
    h1: &[f32],
    dout: &[f32],
    dh0: &mut [f32],
    dh1: &mut [f32],
    grads: Option<&mut [f32]>,
    dx: Option<&mut [f32]>,
    live: Option<&LiveUnits>,
) {
    mlp_backward_with(
        l, p, x, rows, h0, h1, dout, dh0, dh1, grads, dx, live, None, true,
    )
}

/// The part of [`mlp_backward`] that gives the first hidden layer's
/// gradient `dh0 [m, hidden]` (after its ReLU mask), without parameter or
/// input gradients, for a selection of a forward pass's rows: row `t` of
/// `dout [m, out]` belongs to row `rows_of_h[t]` of the forward pass's `h0`,
/// `h1`, which are read in place (the same bits as [`mlp_backward`] over
/// those rows gathered). `live` as for [`mlp_backward`] (of the whole pass).
#[allow(clippy::too_many_arguments)]
pub fn mlp_backward_rows(
    l: Mlp,
    p: &[f32],
    rows_of_h: &[usize],
    h0: &[f32],
    h1: &[f32],
    dout: &[f32],
    dh0: &mut [f32],
    dh1: &mut [f32],
    live: Option<&LiveUnits>,
) {
    let m = rows_of_h.len();
    mlp_backward_with(
        l,
        p,
        &[],
        m,
        h0,
        h1,
        dout,
        dh0,
        dh1,
        None,
        None,
        live,
        Some(rows_of_h),
        true,
    )
}

/// [`mlp_backward`]; with `sparse` false every product is dense (for tests).
#[allow(clippy::too_many_arguments)]
pub(crate) fn mlp_backward_with(
    l: Mlp,
    p: &[f32],
    x: &[f32],
    rows: usize,
    h0: &[f32],
    h1: &[f32],
    dout: &[f32],
    dh0: &mut [f32],
    dh1: &mut [f32],
    mut grads: Option<&mut [f32]>,
    dx: Option<&mut [f32]>,
    live: Option<&LiveUnits>,
    rows_of_h: Option<&[usize]>,
    sparse: bool,
) {
    let h = l.hidden;
    // With rows of h selected, only the masks read h (no gradients here).
    assert!(rows_of_h.is_none() || (grads.is_none() && dx.is_none() && live.is_some()));
    let (h0, h1) = match rows_of_h {
        Some(_) => (h0, h1),
        None => (&h0[..rows * h], &h1[..rows * h]),
    };
    let (dh0, dh1) = (&mut dh0[..rows * h], &mut dh1[..rows * h]);
    // Units dead on every row: their columns of dh after the ReLU mask are ±0.
    let found: LiveUnits;
    let live = match live {
        Some(live) if sparse => live,
        _ => {
            let mut f = LiveUnits::default();
            f.scan(0, h0, rows, h, sparse);
            f.scan(1, h1, rows, h, sparse);
            found = f;
            &found
        }
    };
    let (live0, live1) = (live.list(0), live.list(1));
    // Weight gradient of layer i from its output gradient d and input src,
    // over the output units `ms` (the rows of dW).
    let weight_grads = |g: &mut [f32], i: usize, d: &[f32], src: &[f32], ms: Option<&[u32]>| {
        let (fi, fo) = l.layer(i);
        let a = Strided {
            data: d,
            rs: 1,
            cs: fo,
        };
        gemm_sparse(
            fo,
            fi,
            rows,
            a,
            src,
            fi,
            &mut g[l.w(i)],
            fi,
            Init::Zero,
            false,
            ms,
            None,
        );
    };
    // Input gradient of layer i: dsrc = d · W_i, over the output units `ks`.
    let input_grad = |i: usize, d: &[f32], dsrc: &mut [f32], ks: Option<&[u32]>| {
        let (fi, fo) = l.layer(i);
        let a = Strided {
            data: d,
            rs: fo,
            cs: 1,
        };
        let w = &p[l.w(i)];
        gemm_sparse(
            rows,
            fi,
            fo,
            a,
            w,
            fi,
            dsrc,
            fi,
            Init::Zero,
            false,
            None,
            ks,
        );
    };
    // The ReLU masks and the bias gradients of layers 1 and 0 in one pass
    // over dh when the parameter gradients are wanted.
    let mask = |g: Option<&mut [f32]>, i: usize, hh: &[f32], d: &mut [f32]| match (g, rows_of_h) {
        (Some(g), _) => relu_backward_col_sums(hh, d, rows, h, &mut g[l.b(i)]),
        (None, Some(sel)) => relu_backward_rows(hh, sel, h, d),
        (None, None) => relu_backward(hh, d),
    };
    if let Some(g) = grads.as_deref_mut() {
        weight_grads(g, 2, dout, h1, None);
        col_sums(dout, rows, l.layer(2).1, &mut g[l.b(2)]);
    }
    input_grad(2, dout, dh1, None);
    mask(grads.as_deref_mut(), 1, h1, dh1);
    if let Some(g) = grads.as_deref_mut() {
        weight_grads(g, 1, dh1, h0, live1);
    }
    input_grad(1, dh1, dh0, live1);
    mask(grads.as_deref_mut(), 0, h0, dh0);
    if let Some(g) = grads {
        weight_grads(g, 0, dh0, x, live0);
    }
    if let Some(dx) = dx {
        input_grad(0, dh0, dx, live0);
    }
}

#[cfg(test)]
#[path = "mlp_tests.rs"]
mod tests;
