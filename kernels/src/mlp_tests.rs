//! Tests of [`crate::mlp`]: the passes that leave dead ReLU units out give
//! the dense passes' bits, and the backward pass over selected rows gives
//! that over the same rows gathered.

use super::*;
use crate::dense::tests::data;

/// A critic-shaped MLP (14 → 64 → 64 → 1) with parameters from `seed` whose
/// hidden units `u` with `dead0(u)` / `dead1(u)` get bias −100, dead on every
/// input in [−1, 1); returns the layout, the parameters and their transpose.
fn net_with_dead_units(
    seed: u32,
    dead0: fn(usize) -> bool,
    dead1: fn(usize) -> bool,
) -> (Mlp, Vec<f32>, Vec<f32>) {
    let l = Mlp {
        inp: 14,
        hidden: 64,
        out: 1,
    };
    let mut p = data(l.len(), seed);
    for (layer, dead) in [(0, dead0), (1, dead1)] {
        for (u, b) in p[l.b(layer)].iter_mut().enumerate() {
            if dead(u) {
                *b = -100.0;
            }
        }
    }
    let mut pt = vec![0f32; l.len()];
    l.transposed(&p, &mut pt);
    (l, p, pt)
}

/// With units dead on every row in both hidden layers, the forward and
/// backward passes that leave them out give the dense passes' bits:
/// outputs, activations, every parameter gradient and the input
/// gradient, with the live units from the forward pass, from a forward
/// pass over more rows, and found by the backward pass itself.
#[test]
fn leaving_out_dead_units_changes_no_bit() {
    let (l, p, pt) = net_with_dead_units(41, |u| u % 5 == 2, |u| u % 3 == 0);
    let rows = 64;
    let x = data(rows * l.inp, 42);
    let dout = data(rows * l.out, 43);
    let h = l.hidden;
    let run = |sparse: bool, from_forward: bool, subset: bool| {
        let (mut h0, mut h1, mut out) =
            (vec![0f32; rows * h], vec![0f32; rows * h], vec![0f32; rows]);
        let mut live = LiveUnits::default();
        mlp_forward_with(
            l, &pt, &x, rows, &mut h0, &mut h1, &mut out, &mut live, true, sparse,
        );
        if sparse && crate::dense::skips_dead() {
            let (n0, n1) = (live.list(0).map(|l| l.len()), live.list(1).map(|l| l.len()));
            let dead = |n: Option<usize>| n.is_some_and(|n| n < h);
            assert!(dead(n0) && dead(n1), "no dead units: {n0:?} {n1:?}");
        }
        // The backward pass over the first rows only, with the units of all.
        let r = if subset { rows / 2 } else { rows };
        let (mut dh0, mut dh1) = (vec![0f32; rows * h], vec![0f32; rows * h]);
        let (mut g, mut dx) = (vec![7f32; l.len()], vec![7f32; rows * l.inp]);
        let lv = from_forward.then_some(&live);
        mlp_backward_with(
            l,
            &p,
            &x,
            r,
            &h0,
            &h1,
            &dout,
            &mut dh0,
            &mut dh1,
            Some(&mut g),
            Some(&mut dx),
            lv,
            None,
            sparse,
        );
        [out, h0, h1, g, dx].map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
    };
    for subset in [false, true] {
        let dense = run(false, false, subset);
        assert_eq!(
            run(true, true, subset),
            dense,
            "lists from the forward pass"
        );
        assert_eq!(
            run(true, false, subset),
            dense,
            "lists found by the backward pass"
        );
    }
}

/// The backward pass over selected rows of a forward pass, reading h0
/// and h1 in place, gives the bits of `mlp_backward` over those rows
/// gathered (rows out of order, repeated, none), with dead units in
/// both layers and the live units of the whole pass.
#[test]
fn backward_over_selected_rows_equals_gathered_rows() {
    let (l, p, pt) = net_with_dead_units(51, |u| u % 4 == 1, |u| u % 3 == 2);
    let (rows, h) = (64, l.hidden);
    let x = data(rows * l.inp, 52);
    let (mut h0, mut h1, mut out) = (vec![0f32; rows * h], vec![0f32; rows * h], vec![0f32; rows]);
    let mut live = LiveUnits::default();
    mlp_forward_live(l, &pt, &x, rows, &mut h0, &mut h1, &mut out, &mut live);
    let odd: Vec<usize> = (0..rows).filter(|r| r % 2 == 1).collect();
    let mixed = vec![63, 0, 17, 17, 5, 40, 41, 2];
    for sel in [odd, mixed, (0..rows).collect(), vec![]] {
        let m = sel.len();
        let dout = data(m * l.out, 53);
        let (mut a0, mut a1) = (vec![7f32; rows * h], vec![7f32; rows * h]);
        mlp_backward_rows(l, &p, &sel, &h0, &h1, &dout, &mut a0, &mut a1, Some(&live));
        let gather = |hh: &[f32]| {
            sel.iter()
                .flat_map(|&r| hh[r * h..(r + 1) * h].to_vec())
                .collect::<Vec<_>>()
        };
        let (g0, g1, gx) = (
            gather(&h0),
            gather(&h1),
            sel.iter()
                .flat_map(|&r| x[r * l.inp..(r + 1) * l.inp].to_vec())
                .collect::<Vec<_>>(),
        );
        let (mut b0, mut b1) = (vec![7f32; rows * h], vec![7f32; rows * h]);
        mlp_backward(
            l,
            &p,
            &gx,
            m,
            &g0,
            &g1,
            &dout,
            &mut b0,
            &mut b1,
            None,
            None,
            Some(&live),
        );
        let bits = |v: &[f32]| v[..m * h].iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a0), bits(&b0), "dh0 over rows {sel:?}");
        assert_eq!(bits(&a1), bits(&b1), "dh1 over rows {sel:?}");
        assert!(
            m == 0 || a0[..m * h].iter().any(|&v| v != 0.0),
            "an all-zero dh0 tests nothing"
        );
    }
}
