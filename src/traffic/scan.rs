//! Two scans of one lane's positions that a merge step needs besides the
//! IDM pass (docs/MODEL.md §2 step 1 and §5): how many vehicles are ahead of a
//! point (the merging vehicle's neighbours, `env::observation`) and which is
//! the first vehicle behind a point (the follower of the merging vehicle's
//! projection, which sees it as an extra leader, `kernel::step_lane`).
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
                    for &isa in &isas {
                        assert_eq!(count_ahead(isa, &d, n, x), count, "{isa:?} n {n} x {x}");
                        assert_eq!(first_behind(isa, &d, n, x), first, "{isa:?} n {n} x {x}");
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 2000);
    }
}
