//! A 3-layer ReLU MLP `inp → hidden → hidden → out` over flat `f32`
//! parameters (SPEC §7: actor and critics are 2×64 ReLU nets): layout,
//! forward pass with fused bias + ReLU, and backward pass giving parameter
//! and input gradients, all as calls of [`gemm`](crate::dense::gemm).

use crate::dense::{
    col_sums, gemm, relu_backward, relu_backward_col_sums, transpose, Init, Strided,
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
    let h = l.hidden;
    let layer = |i: usize, src: &[f32], dst: &mut [f32], relu: bool| {
        let (fi, fo) = l.layer(i);
        let a = Strided {
            data: src,
            rs: fi,
            cs: 1,
        };
        gemm(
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
        );
    };
    layer(0, x, h0, true);
    layer(1, &h0[..rows * h], h1, true);
    layer(2, &h1[..rows * h], out, false);
}

/// Backward pass of an MLP given `dout [rows, out]`; parameter gradients
/// into `grads` (same layout as the parameters) when given, input gradient
/// into `dx [rows, inp]` when given. `p` are the (untransposed) parameters.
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
    mut grads: Option<&mut [f32]>,
    dx: Option<&mut [f32]>,
) {
    let h = l.hidden;
    let (h0, h1) = (&h0[..rows * h], &h1[..rows * h]);
    let (dh0, dh1) = (&mut dh0[..rows * h], &mut dh1[..rows * h]);
    // Weight gradient of layer i from its output gradient d and input src.
    let weight_grads = |g: &mut [f32], i: usize, d: &[f32], src: &[f32]| {
        let (fi, fo) = l.layer(i);
        let a = Strided {
            data: d,
            rs: 1,
            cs: fo,
        };
        gemm(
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
        );
    };
    // Input gradient of layer i: dsrc = d · W_i.
    let input_grad = |i: usize, d: &[f32], dsrc: &mut [f32]| {
        let (fi, fo) = l.layer(i);
        let a = Strided {
            data: d,
            rs: fo,
            cs: 1,
        };
        gemm(rows, fi, fo, a, &p[l.w(i)], fi, dsrc, fi, Init::Zero, false);
    };
    // The ReLU masks and the bias gradients of layers 1 and 0 in one pass
    // over dh when the parameter gradients are wanted.
    let mask = |g: Option<&mut [f32]>, i: usize, hh: &[f32], d: &mut [f32]| match g {
        Some(g) => relu_backward_col_sums(hh, d, rows, h, &mut g[l.b(i)]),
        None => relu_backward(hh, d),
    };
    if let Some(g) = grads.as_deref_mut() {
        weight_grads(g, 2, dout, h1);
        col_sums(dout, rows, l.layer(2).1, &mut g[l.b(2)]);
    }
    input_grad(2, dout, dh1);
    mask(grads.as_deref_mut(), 1, h1, dh1);
    if let Some(g) = grads.as_deref_mut() {
        weight_grads(g, 1, dh1, h0);
    }
    input_grad(1, dh1, dh0);
    mask(grads.as_deref_mut(), 0, h0, dh0);
    if let Some(g) = grads {
        weight_grads(g, 0, dh0, x);
    }
    if let Some(dx) = dx {
        input_grad(0, dh0, dx);
    }
}
