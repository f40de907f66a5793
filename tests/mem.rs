//! The memory estimates that the commands check before they allocate
//! (`BatchEnv::bytes_for`, `Replay::bytes_for`; `pipeline::memory`) against
//! what the allocator is actually asked for: this test binary counts every
//! allocation, and the estimate must match the peak of `BatchEnv::new` and
//! `Replay::new` per environment and per row to within a few bytes.

use batchsim::env::BatchEnv;
use batchsim::sac::Replay;
use batchsim::{Approach, Config};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicI64, Ordering::Relaxed};

struct Counting;

static LIVE: AtomicI64 = AtomicI64::new(0);
static PEAK: AtomicI64 = AtomicI64::new(0);

fn grew(n: usize) {
    let live = LIVE.fetch_add(n as i64, Relaxed) + n as i64;
    PEAK.fetch_max(live, Relaxed);
}

// SAFETY: every call goes to the system allocator with the caller's layout;
// the counters only add and subtract the sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size() as i64, Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            LIVE.fetch_sub(l.size() as i64, Relaxed);
            grew(new);
        }
        q
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// The peak of live bytes above the level at the start while `f` runs.
fn peak_of<T>(f: impl FnOnce() -> T) -> (T, i64) {
    let base = LIVE.load(Relaxed);
    PEAK.store(base, Relaxed);
    let v = f();
    (v, PEAK.load(Relaxed) - base)
}

/// One test only, so that no other test allocates while this one counts.
#[test]
fn estimates_equal_the_measured_allocations() {
    let mut wide = Config::default();
    wide.run.approach = Approach::SeqAccel;
    wide.traffic.max_vehicles = 300;
    wide.traffic.max_queue = 1000;
    // rayon's pool starts its threads (and their allocations) once.
    drop(BatchEnv::new(&Config::default(), 64, 1).unwrap());
    for (name, cfg) in [("defaults", Config::default()), ("wide", wide)] {
        // What does not grow with n (the constants: road, powertrain maps).
        let (env, p1) = peak_of(|| BatchEnv::new(&cfg, 1, 3).unwrap());
        drop(env);
        let fixed = p1 - BatchEnv::bytes_for(&cfg, 1) as i64;
        assert!(
            fixed.abs() < 1 << 20,
            "{name}: {fixed} bytes not per environment"
        );
        for n in [777, 4096] {
            let (env, peak) = peak_of(|| BatchEnv::new(&cfg, n, 3).unwrap());
            drop(env);
            let est = BatchEnv::bytes_for(&cfg, n) as i64;
            let per_env = est as f64 / n as f64;
            eprintln!("{name}, {n} envs: estimate {est} B ({per_env:.1} B per env), measured peak {peak} B, fixed {fixed} B");
            // A column of one byte per environment is 777 bytes or more.
            assert!(
                (peak - fixed - est).abs() < 512,
                "{name}, {n} envs: estimate {est}, measured {peak} − {fixed}"
            );
        }
    }
    for (od, ad, cap, batch) in [(12, 2, 100_000, 256), (11, 1, 3_333, 64)] {
        let (r, peak) = peak_of(|| Replay::new(od, ad, cap, batch, 0));
        drop(r);
        assert_eq!(
            peak as u64,
            Replay::bytes_for(od, ad, cap, batch),
            "{od} {ad} {cap}"
        );
    }
}
