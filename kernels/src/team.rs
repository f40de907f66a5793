//! A two-member team that runs the SAC update's phases (docs/MODEL.md §7's update has
//! about a dozen short parallel steps): the calling thread and one helper
//! thread that the team owns and keeps spinning between runs.
//!
//! Why not rayon: rayon put its workers to sleep between the update's
//! parallel loops (~15 % of an update went to the kernel's sleep and wake
//! paths), and even with one rayon `join` per update a sleeping worker joined
//! ~30 µs late, a tenth of an update. The helper here spins for
//! [`SPIN_WINDOW`] after each run, so back-to-back updates (256 per
//! environment step in training) find it awake, then parks.
//!
//! Both members run the same closure, a sequence of [`Member::phase`] calls.
//! A phase is `n` numbered tasks; each member claims tasks from the phase's
//! atomic counter until none are left, then waits until every task of the
//! phase has finished. A member never waits for the other to *arrive*: a
//! claimed task is running, so the wait is bounded, and a helper that comes
//! late finds the early phases done and skips them. Which member runs a task
//! does not change what it computes, so results do not depend on the
//! thread count. With one rayon thread (`--threads 1`) the caller runs alone.

use std::cell::{Cell, UnsafeCell};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering::*};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Most phases one team run may have.
pub const MAX_PHASES: usize = 16;

/// Most tasks of one [`Member::graph`].
pub const MAX_TASKS: usize = 64;

/// How long the helper spins for the next run before it parks.
pub const SPIN_WINDOW: Duration = Duration::from_micros(200);

/// Spin iterations of a member waiting for a phase before it yields its core.
const SPINS: u32 = 1 << 12;

/// An atomic on its own cache line.
#[derive(Default)]
#[repr(align(64))]
struct Padded<T>(T);

/// One flag per task of a graph.
struct Flags([AtomicBool; MAX_TASKS]);

impl Default for Flags {
    fn default() -> Self {
        Self(std::array::from_fn(|_| AtomicBool::new(false)))
    }
}

/// The closure of the current run, lifetime erased (see [`Team::run`]).
type Job = *const (dyn Fn(&Member) + Sync);

/// What the caller and the helper share.
#[derive(Default)]
struct Shared {
    next: [Padded<AtomicUsize>; MAX_PHASES],
    done: [Padded<AtomicUsize>; MAX_PHASES],
    /// Finished flags of the tasks of a [`Member::graph`] (cleared per run).
    finished: Flags,
    /// Set when a task panicked, so the other member stops waiting.
    failed: AtomicBool,
    /// Number of the latest run (the helper runs each run at most once).
    epoch: Padded<AtomicU64>,
    /// Latest run the caller has finished with: the helper must not enter it.
    closed: Padded<AtomicU64>,
    /// Run the helper is inside (0: none).
    inside: Padded<AtomicU64>,
    sleeping: AtomicBool,
    quit: AtomicBool,
    /// Set by the helper once its thread start-up is over.
    ready: AtomicBool,
    job: JobSlot,
}

/// The job pointer, written by the caller before it bumps `epoch` and read
/// by the helper after it has seen that epoch.
struct JobSlot(UnsafeCell<Option<Job>>);

impl Default for JobSlot {
    fn default() -> Self {
        Self(UnsafeCell::new(None))
    }
}

// SAFETY: the slot is written only by the caller while the helper is outside
// any run (`inside` is 0 and `closed` = `epoch`), and read by the helper only
// after an Acquire load of the epoch published after the write.
unsafe impl Sync for JobSlot {}
unsafe impl Send for JobSlot {}

/// Runs closures on the calling thread and one helper thread.
#[derive(Default)]
pub struct Team {
    shared: Arc<Shared>,
    helper: Option<JoinHandle<()>>,
}

/// One member's view of a team run.
pub struct Member<'a> {
    shared: &'a Shared,
    phase: Cell<usize>,
}

/// Sets [`Shared::failed`] if dropped during a panic.
struct PanicFlag<'a>(&'a AtomicBool);

impl Drop for PanicFlag<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.store(true, SeqCst);
        }
    }
}

/// Closes a run and waits until the helper has left it, also when the
/// caller unwinds, so the helper never touches the caller's closure after
/// [`Team::run`] returns.
struct Close<'a>(&'a Shared, u64);

impl Drop for Close<'_> {
    fn drop(&mut self) {
        self.0.closed.0.store(self.1, SeqCst);
        while self.0.inside.0.load(SeqCst) == self.1 {
            std::hint::spin_loop();
        }
    }
}

impl Team {
    /// Run `f` on two members (the caller and the helper) and return when
    /// both are done with it; with a one-thread rayon pool, on the caller only.
    pub fn run<F: Fn(&Member) + Sync>(&mut self, f: F) {
        let sh = &*self.shared;
        for c in sh.next.iter().chain(&sh.done) {
            c.0.store(0, Relaxed);
        }
        for f in &sh.finished.0 {
            f.store(false, Relaxed);
        }
        sh.failed.store(false, Relaxed);
        let caller = Member {
            shared: sh,
            phase: Cell::new(0),
        };
        if rayon::current_num_threads() < 2 {
            f(&caller);
            return;
        }
        if self.helper.is_none() {
            let shared = Arc::clone(&self.shared);
            self.helper = Some(
                std::thread::Builder::new()
                    .name("batchsim-team".into())
                    .spawn(move || helper(&shared))
                    .expect("spawn the team's helper thread"),
            );
            // Thread start-up allocates; let it finish here, not during a
            // later run (updates allocate nothing, tests/no_alloc.rs).
            while !self.shared.ready.load(Acquire) {
                std::thread::yield_now();
            }
        }
        let sh = &*self.shared;
        let job: &(dyn Fn(&Member) + Sync) = &f;
        // SAFETY: the helper reads the job only inside run `e`, and `Close`
        // below keeps this frame (and `f`) alive until it has left run `e`;
        // erasing the lifetime is therefore sound.
        unsafe { *sh.job.0.get() = Some(std::mem::transmute::<_, Job>(job)) };
        let e = sh.epoch.0.fetch_add(1, SeqCst) + 1;
        let _close = Close(sh, e);
        if sh.sleeping.load(SeqCst) {
            if let Some(h) = &self.helper {
                h.thread().unpark();
            }
        }
        f(&caller);
        if sh.failed.load(SeqCst) {
            panic!("a task of the team's helper panicked");
        }
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        if let Some(h) = self.helper.take() {
            self.shared.quit.store(true, SeqCst);
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

/// The helper thread: wait for a run (spin, then park), join it, repeat.
fn helper(sh: &Shared) {
    // Everything `park` needs is set up now, before the first run.
    std::thread::park_timeout(Duration::ZERO);
    sh.ready.store(true, Release);
    let mut seen = 0;
    loop {
        let t0 = Instant::now();
        let mut i = 0u32;
        let e = loop {
            let e = sh.epoch.0.load(Acquire);
            if e > seen {
                break e;
            }
            if sh.quit.load(Relaxed) {
                return;
            }
            i = i.wrapping_add(1);
            if i.is_multiple_of(64) && t0.elapsed() > SPIN_WINDOW {
                sh.sleeping.store(true, SeqCst);
                if sh.epoch.0.load(SeqCst) == seen && !sh.quit.load(SeqCst) {
                    std::thread::park();
                }
                sh.sleeping.store(false, SeqCst);
            }
            std::hint::spin_loop();
        };
        seen = e;
        sh.inside.0.store(e, SeqCst);
        if sh.closed.0.load(SeqCst) < e {
            // SAFETY: run `e` is open and we are inside it, so the caller's
            // closure is alive until we leave (see `Close`).
            let job = unsafe { &*(*sh.job.0.get()).expect("job of an open run") };
            let m = Member {
                shared: sh,
                phase: Cell::new(0),
            };
            // A panic has set `failed` (PanicFlag); the caller reports it.
            let _ = catch_unwind(AssertUnwindSafe(|| job(&m)));
        }
        sh.inside.0.store(0, SeqCst);
    }
}

/// The prerequisites of one task of a [`Member::graph`] (at most 8).
#[derive(Clone, Copy, Default)]
pub struct Deps {
    list: [u8; 8],
    n: u8,
}

impl Deps {
    /// No prerequisites.
    pub const NONE: Deps = Deps { list: [0; 8], n: 0 };

    /// Whether task `j` is one of them.
    pub fn contains(&self, j: usize) -> bool {
        self.list[..self.n as usize]
            .iter()
            .any(|&x| x as usize == j)
    }

    /// Tasks `ids` (each below the dependent task's own index).
    pub fn of(ids: impl IntoIterator<Item = usize>) -> Self {
        let mut d = Self::NONE;
        for i in ids {
            assert!(
                (d.n as usize) < 8 && i < MAX_TASKS,
                "at most 8 prerequisites"
            );
            d.list[d.n as usize] = i as u8;
            d.n += 1;
        }
        d
    }
}

impl Member<'_> {
    /// A phase whose tasks `0..n` are claimed in index order and each waits
    /// only for its own prerequisites `deps(i)` (all below `i`) instead of a
    /// barrier between groups; returns when all `n` have finished. A
    /// prerequisite was claimed before its dependant, so it is running or
    /// done and every wait is bounded.
    pub fn graph(&self, n: usize, deps: impl Fn(usize) -> Deps, task: impl Fn(usize)) {
        assert!(n <= MAX_TASKS, "more than {MAX_TASKS} tasks");
        let sh = self.shared;
        self.phase(n, |i| {
            let d = deps(i);
            for &j in &d.list[..d.n as usize] {
                let j = j as usize;
                assert!(j < i, "task {i} waits for later task {j}");
                wait(sh, || sh.finished.0[j].load(Acquire));
            }
            task(i);
            sh.finished.0[i].store(true, Release);
        });
    }

    /// The next phase: tasks `0..n`, each run once by one member; returns
    /// when all `n` have finished.
    pub fn phase(&self, n: usize, task: impl Fn(usize)) {
        let p = self.phase.get();
        assert!(p < MAX_PHASES, "more than {MAX_PHASES} phases");
        self.phase.set(p + 1);
        let sh = self.shared;
        let (next, done) = (&sh.next[p].0, &sh.done[p].0);
        let _flag = PanicFlag(&sh.failed);
        loop {
            let i = next.fetch_add(1, Relaxed);
            if i >= n {
                break;
            }
            task(i);
            done.fetch_add(1, Release);
        }
        wait(sh, || done.load(Acquire) >= n);
    }
}

/// Spin until `ready()` (briefly, then yielding the core: a busy machine may
/// have put both members on one); panics if a task of the other member did.
fn wait(sh: &Shared, ready: impl Fn() -> bool) {
    let mut spins = 0u32;
    while !ready() {
        if sh.failed.load(Relaxed) {
            panic!("a task of the other team member panicked");
        }
        spins += 1;
        if spins < SPINS {
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
    }

    /// Every task runs exactly once and phases run in order, for 1 and 2
    /// threads; with 2 the helper takes part.
    #[test]
    fn each_task_once_phases_in_order() {
        for threads in [1, 2] {
            let mut team = Team::default();
            let mut helped = false;
            for run in 0..200 {
                let log = Mutex::new(Vec::new());
                let caller = std::thread::current().id();
                pool(threads).install(|| {
                    let caller = std::thread::current().id();
                    team.run(|m| {
                        for p in 0..5 {
                            m.phase(7, |i| {
                                let other = std::thread::current().id() != caller;
                                log.lock().unwrap().push((p, i, other));
                                std::thread::sleep(Duration::from_micros(20));
                            });
                        }
                    })
                });
                let _ = caller;
                let log = log.into_inner().unwrap();
                assert_eq!(log.len(), 35, "run {run}");
                let phases: Vec<usize> = log.iter().map(|e| e.0).collect();
                assert!(phases.windows(2).all(|w| w[0] <= w[1]), "{phases:?}");
                let mut tasks: Vec<_> = log.iter().map(|e| (e.0, e.1)).collect();
                tasks.sort();
                tasks.dedup();
                assert_eq!(tasks.len(), 35, "a task ran twice");
                helped |= log.iter().any(|e| e.2);
            }
            assert_eq!(helped, threads == 2, "{threads} threads");
        }
    }

    /// A graph runs each task once, after all its prerequisites, for 1 and
    /// 2 threads.
    #[test]
    fn graph_respects_prerequisites() {
        for threads in [1, 2] {
            let mut team = Team::default();
            for _ in 0..100 {
                let log = Mutex::new(Vec::new());
                pool(threads).install(|| {
                    team.run(|m| {
                        // Task i waits for i - 1 and i - 3 (a chain with skips).
                        let deps = |i: usize| {
                            Deps::of([i.checked_sub(1), i.checked_sub(3)].into_iter().flatten())
                        };
                        m.graph(20, deps, |i| {
                            std::thread::sleep(Duration::from_micros(10 * (i as u64 % 3)));
                            log.lock().unwrap().push(i);
                        });
                        m.phase(1, |_| log.lock().unwrap().push(99));
                    })
                });
                let log = log.into_inner().unwrap();
                let mut want: Vec<usize> = (0..20).collect();
                want.push(99);
                assert_eq!(log, want, "prerequisites or the phase order broken");
            }
        }
    }

    /// A panicking task (on either member) surfaces as a panic of `run`,
    /// not a hang, and the team runs again afterwards.
    #[test]
    fn panic_propagates() {
        let mut team = Team::default();
        pool(2).install(|| {
            for bad in 0..4 {
                let r = catch_unwind(AssertUnwindSafe(|| {
                    team.run(|m| {
                        m.phase(4, |i| {
                            std::thread::sleep(Duration::from_micros(50));
                            assert!(i != bad, "task {bad} fails");
                        });
                        m.phase(4, |_| {});
                    })
                }));
                assert!(r.is_err());
                let n = AtomicUsize::new(0);
                team.run(|m| m.phase(9, |_| _ = n.fetch_add(1, Relaxed)));
                assert_eq!(n.load(Relaxed), 9);
            }
        });
    }
}
