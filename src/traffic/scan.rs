//! Scans of one lane's positions that a merge step needs besides the IDM
//! pass (docs/MODEL.md §2 step 1 and §5): how many vehicles are ahead of a
//! point (the merging vehicle's neighbours, `env::observation`), which is
//! the first vehicle behind a point (the follower of a merging vehicle on
//! main_out, `junction::Plan`) and where the lane's segments end (the
//! junction's span, `junction::Plan`).
//!
//! The portable forms are the plain iterator expressions. LLVM vectorises
//! the count only in blocks of 16 or 32 slots, so at the usual ≈ 18 vehicles
//! most of it ran as its scalar remainder; the AVX2 and AVX-512 forms compare
//! whole chunks and count the mask bits instead. Their chunks lie on the
//! follower pass's grid (slot 0 alone, then chunks from slot 1: fours under
//! AVX2, eights and then fours under AVX-512), so that a scan right after a
//! lane step loads exactly the vectors that step stored (a load across two
//! stores still in the store buffer waits for both to reach the cache). The
//! last chunk may read into the columns' padding, whose lanes are masked off.
//! The answers are integers from the same IEEE comparisons, so every form
//! gives the same ones.

use super::kernel::{Isa, W};

/// The number of the first `n` slots of `d` with d > x (`d` holds at least
/// n + W − 1 slots: a lane window with its padding).
#[inline(always)]
pub fn count_ahead(isa: Isa, d: &[f64], n: usize, x: f64) -> usize {
    assert!(d.len() >= n + W - 1);
    #[cfg(target_arch = "x86_64")]
    if n > 0 {
        // SAFETY: `Isa::Avx2` / `Isa::Avx512` are chosen only on CPUs with
        // those features (`Road::isa`); `d` holds n + 3 slots (asserted).
        match isa {
            Isa::Avx512 => return unsafe { count_ahead_avx512(d.as_ptr(), n, x) },
            Isa::Avx2 => return unsafe { count_ahead_avx2(d.as_ptr(), n, x) },
            Isa::Portable => {}
        }
    }
    d[..n].iter().filter(|&&di| di > x).count()
}

/// The first of the first `n` slots of `d` with d < x (`d` as in
/// [`count_ahead`]).
#[inline(always)]
pub fn first_behind(isa: Isa, d: &[f64], n: usize, x: f64) -> Option<usize> {
    assert!(d.len() >= n + W - 1);
    #[cfg(target_arch = "x86_64")]
    if n > 0 && isa != Isa::Portable {
        // SAFETY: as in `count_ahead`; AVX-512 is not needed here (this
        // scan runs before the lane step, on stores long retired).
        return unsafe { first_behind_avx2(d.as_ptr(), n, x) };
    }
    d[..n].iter().position(|&di| di < x)
}

/// The first of the first `n` slots of `d` with d < `hi` and the first with
/// d < `lo` (`n` where there is none; `lo` ≤ `hi`, `d` as in
/// [`count_ahead`]): where a lane's segments end (the junction's end and
/// start, `junction::Plan`). It stops at the chunk that holds the second.
#[inline(always)]
pub fn first_below2(isa: Isa, d: &[f64], n: usize, hi: f64, lo: f64) -> (usize, usize) {
    assert!(d.len() >= n + W - 1 && lo <= hi);
    #[cfg(target_arch = "x86_64")]
    if n > 0 {
        // SAFETY: as in `count_ahead`.
        match isa {
            Isa::Avx512 => return unsafe { first_below2_avx512(d.as_ptr(), n, hi, lo) },
            Isa::Avx2 => return unsafe { first_below2_avx2(d.as_ptr(), n, hi, lo) },
            Isa::Portable => {}
        }
    }
    let first = |x: f64| d[..n].iter().position(|&di| di < x).unwrap_or(n);
    (first(hi), first(lo))
}

/// # Safety
/// AVX2; `p` points at n + 3 slots, n ≥ 1.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn first_below2_avx2(p: *const f64, n: usize, hi: f64, lo: f64) -> (usize, usize) {
    use std::arch::x86_64::*;
    let d0 = *p;
    if d0 < lo {
        return (0, 0);
    }
    let mut first_hi = if d0 < hi { Some(0) } else { None };
    let (hv, lv) = (_mm256_set1_pd(hi), _mm256_set1_pd(lo));
    let mut j = 1;
    while j < n {
        let x = _mm256_loadu_pd(p.add(j));
        let valid = valid4(n, j);
        let m_lo = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(x, lv)) as u32 & valid;
        if first_hi.is_none() {
            let m_hi = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(x, hv)) as u32 & valid;
            if m_hi != 0 {
                first_hi = Some(j + m_hi.trailing_zeros() as usize);
            }
        }
        if m_lo != 0 {
            return (first_hi.unwrap_or(n), j + m_lo.trailing_zeros() as usize);
        }
        j += 4;
    }
    (first_hi.unwrap_or(n), n)
}

/// # Safety
/// AVX-512 F and VL; `p` points at n + 3 slots, n ≥ 1.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn first_below2_avx512(p: *const f64, n: usize, hi: f64, lo: f64) -> (usize, usize) {
    use std::arch::x86_64::*;
    let d0 = *p;
    if d0 < lo {
        return (0, 0);
    }
    let mut first_hi = if d0 < hi { Some(0) } else { None };
    let (hv, lv) = (_mm512_set1_pd(hi), _mm512_set1_pd(lo));
    let end8 = 1 + 8 * ((n - 1) / 8);
    let mut j = 1;
    while j < end8 {
        let x = _mm512_loadu_pd(p.add(j));
        let m_lo = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, lv) as u32;
        if first_hi.is_none() {
            let m_hi = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, hv) as u32;
            if m_hi != 0 {
                first_hi = Some(j + m_hi.trailing_zeros() as usize);
            }
        }
        if m_lo != 0 {
            return (first_hi.unwrap_or(n), j + m_lo.trailing_zeros() as usize);
        }
        j += 8;
    }
    let (hv, lv) = (_mm512_castpd512_pd256(hv), _mm512_castpd512_pd256(lv));
    while j < n {
        let x = _mm256_loadu_pd(p.add(j));
        let valid = valid4(n, j);
        let m_lo = _mm256_cmp_pd_mask::<_CMP_LT_OQ>(x, lv) as u32 & valid;
        if first_hi.is_none() {
            let m_hi = _mm256_cmp_pd_mask::<_CMP_LT_OQ>(x, hv) as u32 & valid;
            if m_hi != 0 {
                first_hi = Some(j + m_hi.trailing_zeros() as usize);
            }
        }
        if m_lo != 0 {
            return (first_hi.unwrap_or(n), j + m_lo.trailing_zeros() as usize);
        }
        j += 4;
    }
    (first_hi.unwrap_or(n), n)
}

/// [`first_below2`] for a lane sorted front first, where the second answer
/// is usually below 9: slot 0 and slots 1–8 are compared at once (without
/// branches), the rest only when all of them lie at or above `lo`.
#[inline(always)]
pub fn segments(isa: Isa, d: &[f64], n: usize, hi: f64, lo: f64) -> (usize, usize) {
    #[cfg(target_arch = "x86_64")]
    if n > 0 && isa == Isa::Avx512 {
        assert!(d.len() >= n + W - 1 && lo <= hi);
        // SAFETY: AVX-512 F and VL (`Road::isa`); the load is masked to the
        // slots 1..n.
        let (a, b) = unsafe {
            use std::arch::x86_64::*;
            let p = d.as_ptr();
            let valid = ((1u32 << (n - 1).min(8)) - 1) as u8;
            let x = _mm512_maskz_loadu_pd(valid, p.add(1));
            let out = 0x100 | !valid as u32;
            let m_hi = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, _mm512_set1_pd(hi)) as u32 | out;
            let m_lo = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, _mm512_set1_pd(lo)) as u32 | out;
            let d0 = *p;
            let a = if d0 < hi {
                0
            } else {
                1 + m_hi.trailing_zeros() as usize
            };
            let b = if d0 < lo {
                0
            } else {
                1 + m_lo.trailing_zeros() as usize
            };
            (a.min(n), b.min(n))
        };
        if b < 9 || n <= 9 {
            return (a, b);
        }
    }
    first_below2(isa, d, n, hi, lo)
}

/// Lanes of a four-wide chunk at slot j that hold vehicles (of n).
#[inline(always)]
fn valid4(n: usize, j: usize) -> u32 {
    (1u32 << (n - j).min(4)) - 1
}

/// # Safety
/// AVX2; `p` points at n + 3 slots, n ≥ 1.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn count_ahead_avx2(p: *const f64, n: usize, x: f64) -> usize {
    use std::arch::x86_64::*;
    let xv = _mm256_set1_pd(x);
    let mut k = (*p > x) as u32;
    let mut j = 1;
    while j < n {
        let m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_loadu_pd(p.add(j)), xv));
        k += (m as u32 & valid4(n, j)).count_ones();
        j += 4;
    }
    k as usize
}

/// # Safety
/// AVX-512 F and VL; `p` points at n + 3 slots, n ≥ 1.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn count_ahead_avx512(p: *const f64, n: usize, x: f64) -> usize {
    use std::arch::x86_64::*;
    let xv = _mm512_set1_pd(x);
    let mut k = (*p > x) as u32;
    let end8 = 1 + 8 * ((n - 1) / 8);
    let mut j = 1;
    while j < end8 {
        k += _mm512_cmp_pd_mask::<_CMP_GT_OQ>(_mm512_loadu_pd(p.add(j)), xv).count_ones();
        j += 8;
    }
    let xv = _mm512_castpd512_pd256(xv);
    while j < n {
        let m = _mm256_cmp_pd_mask::<_CMP_GT_OQ>(_mm256_loadu_pd(p.add(j)), xv) as u32;
        k += (m & valid4(n, j)).count_ones();
        j += 4;
    }
    k as usize
}

/// # Safety
/// AVX2; `p` points at n + 3 slots, n ≥ 1.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn first_behind_avx2(p: *const f64, n: usize, x: f64) -> Option<usize> {
    use std::arch::x86_64::*;
    if *p < x {
        return Some(0);
    }
    let xv = _mm256_set1_pd(x);
    let mut j = 1;
    while j < n {
        let m = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(_mm256_loadu_pd(p.add(j)), xv));
        let m = m as u32 & valid4(n, j);
        if m != 0 {
            return Some(j + m.trailing_zeros() as usize);
        }
        j += 4;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{uniform, SeedableRng, Xoshiro256PlusPlus};

    /// Every build against the iterator expressions, for 0–41 vehicles,
    /// sorted and unsorted positions, NaN in the padding, and points on,
    /// between and beyond the vehicles.
    #[test]
    fn vector_scans_equal_the_iterators() {
        let mut isas = vec![Isa::Portable];
        if super::super::cpu_has_avx2_fma() {
            isas.push(Isa::Avx2);
        }
        if super::super::cpu_has_avx512() {
            isas.push(Isa::Avx512);
        }
        let mut g = Xoshiro256PlusPlus::seed_from_u64(9);
        let mut checked = 0;
        for n in 0..=41usize {
            for sorted in [true, false] {
                let mut d: Vec<f64> = (0..n).map(|_| 500.0 * uniform(&mut g) - 250.0).collect();
                if sorted {
                    d.sort_by(|a, b| b.total_cmp(a));
                }
                d.extend([f64::NAN; W - 1]);
                let mut xs: Vec<f64> = d[..n].to_vec();
                xs.extend([-1e9, 1e9, 0.0, f64::NAN]);
                xs.extend((0..8).map(|_| 500.0 * uniform(&mut g) - 250.0));
                for &x in &xs {
                    let count = d[..n].iter().filter(|&&di| di > x).count();
                    let first = d[..n].iter().position(|&di| di < x);
                    let lo = x - 30.0 * uniform(&mut g);
                    let below = |y: f64| d[..n].iter().position(|&di| di < y).unwrap_or(n);
                    for &isa in &isas {
                        assert_eq!(count_ahead(isa, &d, n, x), count, "{isa:?} n {n} x {x}");
                        assert_eq!(first_behind(isa, &d, n, x), first, "{isa:?} n {n} x {x}");
                        if !x.is_nan() {
                            let two = first_below2(isa, &d, n, x, lo);
                            assert_eq!(two, (below(x), below(lo)), "{isa:?} n {n} x {x} lo {lo}");
                            if sorted {
                                let seg = segments(isa, &d, n, x, lo);
                                assert_eq!(seg, two, "{isa:?} n {n} x {x} lo {lo}");
                            }
                        }
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 2000);
    }
}
