//! The fused SAC update allocates nothing after `Workspace::new`, with and
//! without input batch norm, on 1 and 2 rayon threads, and its results are
//! bit-identical for both thread counts. One test in this binary, so that
//! the counting allocator sees only the updates.

use batchsim_kernels::sac::{update, Batch, Dims, Hyper, State, Workspace};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Counts heap allocations.
struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

const D: Dims = Dims {
    obs: 12,
    act: 2,
    hidden: 64,
};
const N: usize = 256;

fn state(batch_norm: bool) -> State {
    let mut s = State::zeros(D);
    for (i, v) in s.actor.iter_mut().chain(s.q.iter_mut()).enumerate() {
        *v = ((i * 37 % 101) as f32 / 500.0) - 0.1;
    }
    s.q_target.copy_from_slice(&s.q);
    if batch_norm {
        s = s.with_batch_norm();
    }
    s
}

fn col(len: usize, k: usize) -> Vec<f32> {
    (0..len)
        .map(|i| ((i * k % 29) as f32 / 14.5) - 1.0 + (i % 12) as f32)
        .collect()
}

const HY: Hyper = Hyper {
    gamma: 0.99,
    tau: 0.005,
    lr: 3e-4,
    log_std_min: -5.0,
    log_std_max: 2.0,
    target_entropy: -2.0,
};

/// The columns of one fixed batch.
struct Data {
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next_obs: Vec<f32>,
    term: Vec<f32>,
    eps_next: Vec<f32>,
    eps: Vec<f32>,
}

impl Data {
    fn new() -> Self {
        Self {
            obs: col(N * 12, 13),
            act: col(N * 2, 7).iter().map(|a| a.clamp(-1.0, 1.0)).collect(),
            rew: col(N, 3),
            next_obs: col(N * 12, 11),
            term: vec![0.0; N],
            eps_next: col(N * 2, 5),
            eps: col(N * 2, 17),
        }
    }
    fn batch(&self) -> Batch<'_> {
        Batch {
            n: N,
            obs: &self.obs,
            act: &self.act,
            rew: &self.rew,
            next_obs: &self.next_obs,
            term: &self.term,
            eps_next: &self.eps_next,
            eps: &self.eps,
        }
    }
}

/// `updates` updates on `pool`; returns the final state and the heap
/// allocations counted during the last `updates - 5` of them.
fn run(batch_norm: bool, pool: &rayon::ThreadPool, d: &Data, updates: usize) -> (State, usize) {
    let b = d.batch();
    let mut s = state(batch_norm);
    let mut ws = Workspace::new(D, N);
    ws.sync(&s);
    let allocs = pool.install(|| {
        for _ in 0..5 {
            update(&mut s, &HY, &b, &mut ws);
        }
        let a0 = ALLOCS.load(Ordering::Relaxed);
        for _ in 5..updates {
            update(&mut s, &HY, &b, &mut ws);
        }
        ALLOCS.load(Ordering::Relaxed) - a0
    });
    (s, allocs)
}

#[test]
fn updates_allocate_nothing_and_match_across_thread_counts() {
    let d = Data::new();
    // Both pools live through the whole test, and every worker has done an
    // update of its own before anything is counted: thread start-up and
    // faer's per-thread matmul scratch (a lazily allocated thread-local)
    // allocate once per thread, whichever worker the warm-up happens to use.
    let pool = |n: usize| {
        let p = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        p.broadcast(|_| {
            let mut s = state(false);
            let mut ws = Workspace::new(D, N);
            ws.sync(&s);
            update(&mut s, &HY, &d.batch(), &mut ws);
        });
        p
    };
    let (p1, p2) = (pool(1), pool(2));
    for batch_norm in [false, true] {
        let (s1, a1) = run(batch_norm, &p1, &d, 40);
        let (s2, a2) = run(batch_norm, &p2, &d, 40);
        assert_eq!(
            (a1, a2),
            (0, 0),
            "batch norm {batch_norm}: heap allocations"
        );
        assert!(s1 == s2, "batch norm {batch_norm}: 1 and 2 threads differ");
        assert!(s1.actor.iter().chain(&s1.bn).all(|v| v.is_finite()));
        assert_eq!(s1.batch_norm(), batch_norm);
    }
}
