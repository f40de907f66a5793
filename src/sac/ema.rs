//! Exponential moving average of the actor's weights (`sac.actor_ema_horizon`),
//! the policy that evaluation uses.
//!
//! SAC's actor keeps moving with every minibatch: in this project's co-opt
//! runs, checkpoints 25 000 steps apart ranged from 0 to 53 collisions in
//! 12 000 test episodes. Averaging the weights over the end of training
//! (Polyak averaging of the iterates, as in stochastic weight averaging,
//! Izmailov et al. 2018; Nikishin et al. 2018 for RL) removes most of that
//! noise: seed 0's 1M-step run gave 1, 1 and 3 collisions on three test
//! seeds with the average against 3, 7 and 2 with the last weights.
//! Training itself is unchanged: the average only observes the actor.
//!
//! After update t (1-based) the average moves toward the actor's weights by
//! τ_t = 1 / clamp(t / 10, 1, H): the first update copies the weights, the
//! window then grows with the run (a tenth of the updates so far, so early
//! weights fade as (s/t)^10) up to the horizon H. The average is kept in f64
//! (τ is as small as 1e-5) and saved in the checkpoint as `ema.actor.*` (F64)
//! with its update count `ema.updates`.

/// Window growth: the window is this fraction of the updates so far (until H).
pub const WINDOW_FRACTION: f64 = 0.1;

/// Running average of the actor's flat parameter vector.
#[derive(Debug, Clone, PartialEq)]
pub struct ActorEma {
    horizon: f64,
    updates: u64,
    w: Vec<f64>,
}

impl ActorEma {
    /// An empty average over `n` parameters with horizon `horizon` updates (> 0).
    pub fn new(horizon: f64, n: usize) -> Self {
        assert!(horizon > 0.0, "horizon must be positive");
        Self {
            horizon,
            updates: 0,
            w: vec![0.0; n],
        }
    }

    /// An average restored from a checkpoint.
    pub fn from_parts(horizon: f64, updates: u64, w: Vec<f64>) -> Self {
        assert!(horizon > 0.0, "horizon must be positive");
        Self {
            horizon,
            updates,
            w,
        }
    }

    /// The step size of the next update.
    pub fn next_tau(&self) -> f64 {
        let t = (self.updates + 1) as f64;
        1.0 / (t * WINDOW_FRACTION).clamp(1.0, self.horizon)
    }

    /// Fold in the actor's weights after one more update.
    pub fn update(&mut self, actor: &[f32]) {
        assert_eq!(actor.len(), self.w.len(), "actor size");
        let tau = self.next_tau();
        for (w, &a) in self.w.iter_mut().zip(actor) {
            *w += tau * (f64::from(a) - *w);
        }
        self.updates += 1;
    }

    /// The horizon H \[updates].
    pub fn horizon(&self) -> f64 {
        self.horizon
    }

    /// Updates folded in so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// The averaged weights (f64).
    pub fn weights(&self) -> &[f64] {
        &self.w
    }

    /// The averaged weights rounded to the networks' f32.
    pub fn weights_f32(&self) -> Vec<f32> {
        self.w.iter().map(|&x| x as f32).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_update_copies_and_constant_weights_stay() {
        let mut e = ActorEma::new(100.0, 3);
        e.update(&[1.0, -2.0, 0.5]);
        assert_eq!(e.weights(), &[1.0, -2.0, 0.5]);
        for _ in 0..1000 {
            e.update(&[1.0, -2.0, 0.5]);
        }
        assert_eq!(e.weights(), &[1.0, -2.0, 0.5]);
        assert_eq!(e.updates(), 1001);
    }

    /// Against the recurrence computed by hand: for t ≤ 10 the window is
    /// one update (copy), then τ = 10/t until t/10 reaches the horizon.
    #[test]
    fn matches_the_hand_recurrence() {
        let (h, n) = (25.0, 600u64);
        let mut e = ActorEma::new(h, 1);
        let mut want = 0f64;
        for t in 1..=n {
            let a = ((t * 7919) % 101) as f32 / 101.0;
            let tau = if t <= 10 {
                1.0
            } else if (t as f64) / 10.0 < h {
                10.0 / t as f64
            } else {
                1.0 / h
            };
            want += tau * (f64::from(a) - want);
            e.update(&[a]);
            assert!((e.weights()[0] - want).abs() < 1e-12, "t {t}");
        }
        assert_eq!(e.next_tau(), 1.0 / h);
    }

    /// A step change of the weights is followed with the horizon's time constant.
    #[test]
    fn follows_a_step_with_the_horizon() {
        let h = 1000.0;
        let mut e = ActorEma::from_parts(h, 1_000_000, vec![0.0]);
        for _ in 0..1000 {
            e.update(&[1.0]);
        }
        let want = 1.0 - (1.0 - 1.0 / h).powi(1000);
        assert!((e.weights()[0] - want).abs() < 1e-12);
        assert!((want - (1.0 - (-1f64).exp())).abs() < 1e-3);
    }
}
