//! Where a merge step's time goes: an opt-in per-phase clock for
//! `EnvBlock::step` (`bench env --phases`; issue 3 asks for the per-phase
//! split of the environment's time).
//!
//! The step is generic over a [`Timer`]: [`NoTimer`] is a zero-sized no-op,
//! so the ordinary step compiles exactly as it would without this module;
//! [`TickTimer`] reads the time-stamp counter (x86_64; a monotonic clock in
//! nanoseconds elsewhere) at every phase boundary and charges the interval
//! to the phase that just ended. A read costs a few tens of cycles, so an
//! instrumented step runs measurably slower than an ordinary one: the split
//! is a profile, not the headline figure. Timing changes no result (tested).

/// The phases of one environment's merge step, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The action through the powertrain and the merging vehicle's kinematics.
    Powertrain = 0,
    /// The main road's traffic step, with the merging vehicle as extra leader.
    Traffic = 1,
    /// Neighbours, termination, reward terms, episode statistics and the
    /// observation rows.
    Observe = 2,
    /// The inter-episode traffic buffer (only after an episode ended).
    Buffer = 3,
    /// The next episode's start (only after an episode ended).
    Reset = 4,
}

/// Number of [`Phase`]s.
pub const PHASES: usize = 5;

/// Phase names as `bench env` reports them (JSON keys), in [`Phase`] order.
pub const PHASE_NAMES: [&str; PHASES] = ["powertrain", "traffic", "observe", "buffer", "reset"];

/// A clock that charges time to phases.
pub trait Timer {
    /// Start timing (the first phase begins now).
    fn start(&mut self);
    /// The phase `p` ends now; the next one begins.
    fn lap(&mut self, p: Phase);
}

/// The ordinary step: no clock at all.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoTimer;

impl Timer for NoTimer {
    #[inline(always)]
    fn start(&mut self) {}
    #[inline(always)]
    fn lap(&mut self, _: Phase) {}
}

/// Ticks charged to each phase (see [`ticks`] for the unit).
#[derive(Debug, Default, Clone, Copy)]
pub struct TickTimer {
    last: u64,
    pub ticks: [u64; PHASES],
}

impl Timer for TickTimer {
    #[inline(always)]
    fn start(&mut self) {
        self.last = ticks();
    }
    #[inline(always)]
    fn lap(&mut self, p: Phase) {
        let t = ticks();
        self.ticks[p as usize] += t.wrapping_sub(self.last);
        self.last = t;
    }
}

/// The time-stamp counter on x86_64 (constant rate on the CPUs this runs
/// on; [`Calibration::ticks_per_second`] calibrates it against the wall
/// clock), a monotonic nanosecond clock elsewhere.
#[inline(always)]
pub fn ticks() -> u64 {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: `rdtsc` is available on every x86_64 CPU and has no
        // preconditions.
        unsafe { std::arch::x86_64::_rdtsc() }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        use std::sync::OnceLock;
        use std::time::Instant;
        static T0: OnceLock<Instant> = OnceLock::new();
        T0.get_or_init(Instant::now).elapsed().as_nanos() as u64
    }
}

/// A wall-clock reference for converting ticks to seconds: take one
/// [`Calibration::start`] before and [`Calibration::ticks_per_second`] after
/// the timed work (the longer the interval, the better the estimate).
#[derive(Debug, Clone, Copy)]
pub struct Calibration {
    t: std::time::Instant,
    c: u64,
}

impl Calibration {
    pub fn start() -> Self {
        Self {
            t: std::time::Instant::now(),
            c: ticks(),
        }
    }

    /// Ticks per second since [`Calibration::start`].
    pub fn ticks_per_second(&self) -> f64 {
        let c = ticks().wrapping_sub(self.c) as f64;
        let s = self.t.elapsed().as_secs_f64();
        if s > 0.0 {
            c / s
        } else {
            f64::NAN
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn laps_charge_the_phase_that_ended() {
        let mut t = TickTimer::default();
        t.start();
        std::thread::sleep(std::time::Duration::from_millis(20));
        t.lap(Phase::Traffic);
        t.lap(Phase::Observe);
        let cal_after = t.ticks;
        assert!(cal_after[Phase::Traffic as usize] > 0);
        assert_eq!(cal_after[Phase::Powertrain as usize], 0);
        assert_eq!(cal_after[Phase::Buffer as usize], 0);
        // The sleep went to Traffic: far more than the empty Observe lap.
        assert!(cal_after[Phase::Traffic as usize] > 100 * cal_after[Phase::Observe as usize]);
    }

    #[test]
    fn calibration_matches_a_sleep() {
        let cal = Calibration::start();
        let c0 = ticks();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let hz = cal.ticks_per_second();
        let s = ticks().wrapping_sub(c0) as f64 / hz;
        assert!(hz.is_finite() && hz > 1e6, "{hz}");
        assert!((0.045..0.5).contains(&s), "{s} s");
    }
}
