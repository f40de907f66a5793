//! Large zeroed f32 columns backed by transparent huge pages where the
//! kernel offers them (Linux `madvise(MADV_HUGEPAGE)`; a hint, never an
//! error).
//!
//! The replay buffer (docs/MODEL.md §7: 1 000 000 transitions, ≈ 104 MB) is read at
//! 256 random rows per update. With 4 KiB pages nearly every row costs a
//! TLB miss and a page walk on top of its cache misses; with 2 MiB pages
//! the whole buffer fits the second-level TLB. Contents and results are
//! unchanged: only the page size differs.

/// Columns at least this large (bytes) ask for huge pages.
const HUGE_MIN_BYTES: usize = 4 << 20;
/// The huge page size on x86-64 Linux.
#[cfg(target_os = "linux")]
const HUGE_PAGE: usize = 2 << 20;

/// `n` zeros, in memory the kernel is asked to back with huge pages when it
/// is large enough. The pages are not touched here (the allocation is
/// zero-filled lazily), so the first write faults them in as huge pages.
pub fn zeroed_f32(n: usize) -> Vec<f32> {
    let v = vec![0.0f32; n];
    if n * 4 >= HUGE_MIN_BYTES {
        advise_huge(v.as_ptr() as usize, n * 4);
    }
    v
}

#[cfg(target_os = "linux")]
fn advise_huge(addr: usize, len: usize) {
    // Only whole huge pages inside the allocation.
    let start = addr.next_multiple_of(HUGE_PAGE);
    let end = (addr + len) / HUGE_PAGE * HUGE_PAGE;
    if end > start {
        // SAFETY: [start, end) lies inside a live allocation of ours;
        // MADV_HUGEPAGE changes only how it is backed, not its contents.
        unsafe {
            libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_huge(_addr: usize, _len: usize) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn huge_columns_are_zeroed_and_writable() {
        for n in [0, 1, 1000, (HUGE_MIN_BYTES / 4) + 3, 3 << 20] {
            let mut v = zeroed_f32(n);
            assert_eq!(v.len(), n);
            assert!(v.iter().all(|&x| x == 0.0));
            for (i, x) in v.iter_mut().enumerate().step_by(4099) {
                *x = i as f32;
            }
            assert!(v
                .iter()
                .enumerate()
                .step_by(4099)
                .all(|(i, &x)| x == i as f32));
        }
    }
}
