//! One chunk of the vector follower passes (docs/MODEL.md §2 steps 1–3):
//! the IDM plan, the extra leaders' check, finalisation and move of 4 (AVX2,
//! `kernel`) or 8 (AVX-512, `kernel512`) vehicles, as one macro for both
//! widths so that the two passes cannot drift apart, with the constants it
//! broadcasts and the mask helpers it uses.

use super::idm::IdmConsts;

/// The vector passes' constants, as scalars ([`Consts::new`]) or broadcast
/// to one width ([`map_consts`]).
#[derive(Clone, Copy)]
pub(super) struct Consts<T> {
    pub len: T,
    pub tau: T,
    pub min_gap: T,
    pub inv2: T,
    pub eps: T,
    pub accel: T,
    pub dt: T,
    pub inv_dt: T,
    pub edv: T,
    pub zero: T,
    pub one: T,
}

impl Consts<f64> {
    #[inline(always)]
    pub(super) fn new(c: &IdmConsts, length: f64) -> Self {
        Self {
            len: length,
            tau: c.tau,
            min_gap: c.min_gap,
            inv2: c.inv_two_sqrt_ab,
            eps: super::idm::GAP_EPS,
            accel: c.accel,
            dt: c.dt,
            inv_dt: c.inv_dt,
            edv: c.emergency_dv,
            zero: 0.0,
            one: 1.0,
        }
    }
}

/// Every field of a [`Consts`] through `$f` (a broadcast or a cast
/// intrinsic; a macro, not a closure, so that it compiles inline with the
/// caller's target features).
macro_rules! map_consts {
    ($k:expr, $f:path) => {{
        let k = $k;
        Consts {
            len: $f(k.len),
            tau: $f(k.tau),
            min_gap: $f(k.min_gap),
            inv2: $f(k.inv2),
            eps: $f(k.eps),
            accel: $f(k.accel),
            dt: $f(k.dt),
            inv_dt: $f(k.inv_dt),
            edv: $f(k.edv),
            zero: $f(k.zero),
            one: $f(k.one),
        }
    }};
}
pub(super) use map_consts;

/// The IDM plan, finalisation and move of one chunk of 4 (AVX2) or 8
/// (AVX-512) vehicles starting at slot `$i`, from their old d and v (`$dd`,
/// `$vv`) and their leaders' (`$dl`, `$vl`): `IdmConsts::follow_vpos_inv::<true>`
/// and `IdmConsts::finalize` operation by operation, hence the portable
/// pass's bits, but for two operations that cannot change a result and that
/// the two multiply/min/max pipes of some CPUs pay for (the bit-identity
/// test against the portable pass covers both): the product v·T when T = 1
/// (`$tau1`), and the clamp of v_pos at 0. One definition for both widths,
/// so that the two vector passes cannot drift apart.
///
/// With the plan's [`Check`](super::kernel::Check) (`$chk`, its `dl` and `v` broadcast in `$xdl`,
/// `$xv`), the chunk's tested lanes also get `junction::may_bind`'s test,
/// operation by operation, against all extras at once; a flagged lane (rare)
/// has its v_pos lowered by every extra (`junction::lower_chunk`) before
/// finalising, as in the portable pass.
macro_rules! chunk {
    (4, $($rest:tt)*) => {
        chunk!(@ [4, _mm256_loadu_pd, _mm256_storeu_pd, _mm256_sub_pd, _mm256_add_pd,
                  _mm256_mul_pd, _mm256_div_pd, _mm256_max_pd, _mm256_min_pd, _mm256_set1_pd,
                  gt_mask4, mask_min4] $($rest)*)
    };
    (8, $($rest:tt)*) => {
        chunk!(@ [8, _mm512_loadu_pd, _mm512_storeu_pd, _mm512_sub_pd, _mm512_add_pd,
                  _mm512_mul_pd, _mm512_div_pd, _mm512_max_pd, _mm512_min_pd, _mm512_set1_pd,
                  gt_mask8, mask_min8] $($rest)*)
    };
    (@ [$w:literal, $load:ident, $store:ident, $sub:ident, $add:ident, $mul:ident, $div:ident,
        $max:ident, $min:ident, $set1:ident, $gt:ident, $mask_min:ident]
     $k:expr, $accel:expr, $tau1:expr, $p:expr, $i:expr,
     $dd:expr, $vv:expr, $dl:expr, $vl:expr, $c:expr, $chk:expr, $xdl:expr, $xv:expr) => {{
        let (k, p, i) = (&$k, &$p, $i);
        let (dd, vv, dl, vl) = ($dd, $vv, $dl, $vl);
        let vv0 = $load(p.v0.add(i));
        let iv = $load(p.iv.add(i));
        // IdmConsts::follow_vpos_inv::<true>, operation by operation.
        let gap = $sub($sub(dl, k.len), dd);
        // v·T is v itself when T = 1 (a product with 1 is exact).
        let vt = if $tau1 { vv } else { $mul(vv, k.tau) };
        let dyn_gap = $add(vt, $mul($mul(vv, $sub(vv, vl)), k.inv2));
        let s_star = $add(k.min_gap, $max(dyn_gap, k.zero));
        let s = $max(gap, k.eps);
        let r = $mul(vv, iv);
        let r2 = $mul(r, r);
        let r4 = $mul(r2, r2);
        let q = $div($mul(s_star, s_star), $mul(s, s));
        let acc = $mul(k.accel, $sub($sub(k.one, r4), q));
        // v_pos without its clamp at 0: finalising gives the same speed
        // (below 0 the result is v_lo ≥ +0 either way, and v + acc·Δt is
        // never −0 because v never is), so the clamp is left out here.
        let vpos = $add(vv, $mul(acc, k.dt));
        let chk: Check<'_> = $chk;
        let vpos = if i + $w > chk.from {
            // junction::may_bind against all extras at once.
            let dyn_x = $add(vt, $mul($mul(vv, $sub(vv, $xv)), k.inv2));
            let s_star_x = $add(k.min_gap, $max(dyn_x, k.zero));
            let mut m = $gt!($mul(s_star_x, s), $mul(s_star, $sub($xdl, dd)));
            // Lanes before `from` or past the lane's end are not tested.
            m &= chk.lanes(i, $w);
            if m != 0 {
                // The flagged lanes' v_pos lowered by every extra: the IDM
                // operation by operation as above, the lane's v·T and speed
                // term reused (no call: a call here would make the pass keep
                // its constants on the stack).
                let mut low = vpos;
                for x in chk.plan.extras().iter().filter(|x| x.from != usize::MAX) {
                    let (xl, xv) = ($set1(x.dl), $set1(x.v));
                    let gap = $sub(xl, dd);
                    let dyn_gap = $add(vt, $mul($mul(vv, $sub(vv, xv)), k.inv2));
                    let s_star = $add(k.min_gap, $max(dyn_gap, k.zero));
                    let s = $max(gap, k.eps);
                    let q = $div($mul(s_star, s_star), $mul(s, s));
                    let acc = $mul(k.accel, $sub($sub(k.one, r4), q));
                    low = $min(low, $add(vv, $mul(acc, k.dt)));
                }
                $mask_min!(vpos, m, low)
            } else {
                vpos
            }
        } else {
            vpos
        };
        // IdmConsts::finalize.
        let v_hi = $min(vpos, vv0);
        let v_lo = $max($sub(vv, k.edv), k.zero);
        let vn = $max(v_lo, v_hi);
        if $accel {
            $store(p.a.add(i), $mul($sub(vn, vv), k.inv_dt));
        }
        $store(p.v.add(i), vn);
        $store(p.d.add(i), $add(dd, $mul(vn, k.dt)));
    }};
}
pub(super) use chunk;

/// Lanes of four where a > b, as mask bits (AVX).
macro_rules! gt_mask4 {
    ($a:expr, $b:expr) => {
        _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>($a, $b)) as u32
    };
}
pub(super) use gt_mask4;

/// `a` with the lanes of mask bits `m` replaced by min(a, b) (AVX2).
macro_rules! mask_min4 {
    ($a:expr, $m:expr, $b:expr) => {{
        let bits = _mm256_set_epi64x(8, 4, 2, 1);
        let sel = _mm256_cmpeq_epi64(_mm256_and_si256(_mm256_set1_epi64x($m as i64), bits), bits);
        _mm256_blendv_pd($a, _mm256_min_pd($a, $b), _mm256_castsi256_pd(sel))
    }};
}
pub(super) use mask_min4;

/// `a` with the lanes of mask bits `m` replaced by min(a, b) (AVX-512 F).
macro_rules! mask_min8 {
    ($a:expr, $m:expr, $b:expr) => {
        _mm512_mask_min_pd($a, $m as u8, $a, $b)
    };
}
pub(super) use mask_min8;

/// Lanes of eight where a > b, as mask bits (AVX-512 F).
macro_rules! gt_mask8 {
    ($a:expr, $b:expr) => {
        _mm512_cmp_pd_mask::<_CMP_GT_OQ>($a, $b) as u32
    };
}
pub(super) use gt_mask8;
