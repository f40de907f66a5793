//! Tests of the lane columns (`super`): random traffic ordered and spaced,
//! the buffer's k quiet steps at once equal to k single ones, and a merging
//! vehicle on the junction slowing its follower.

use super::*;
use crate::rng::{SeedableRng, Xoshiro256PlusPlus};

#[test]
fn random_traffic_is_ordered_and_spaced() {
    let cfg = Config::default();
    let road = Road::new(&cfg);
    let mut t = TrafficBlock::new(&road, 1);
    let mut g = Xoshiro256PlusPlus::seed_from_u64(11);
    let mut counts = 0usize;
    for step in 0..6000 {
        t.step_env_random(&road, 0, &mut g, None);
        let d = t.positions(0);
        for w in d.windows(2) {
            assert!(w[0] - 5.0 - w[1] > 0.0, "overlap at step {step}");
        }
        assert!(d.iter().all(|&x| x >= road.insert_d && x <= road.remove_d));
        counts += t.count(0);
    }
    let mean = counts as f64 / 6000.0;
    // docs/MODEL.md: about 18 vehicles on the road on average.
    assert!((8.0..30.0).contains(&mean), "{mean}");
}

/// `run_quiet(k)` is k quiet steps, bit for bit: every slot, counter,
/// queue and stream position, on a default road and on one small enough
/// that vehicles find it full and queues overflow.
#[test]
fn run_quiet_is_repeated_quiet_steps() {
    let mut small = Config::default();
    small.traffic.max_vehicles = 6;
    small.traffic.max_queue = 2;
    for cfg in [Config::default(), small] {
        let road = Road::new(&cfg);
        let mut a = TrafficBlock::new(&road, 3);
        let mut b = a.clone();
        let seeds = |k: u64| (0..3).map(move |e| Xoshiro256PlusPlus::seed_from_u64(k * 10 + e));
        let (mut ga, mut gb): (Vec<_>, Vec<_>) = (seeds(1).collect(), seeds(1).collect());
        for round in 0..40u32 {
            for e in 0..3 {
                let k = (round * 7 + e as u32 * 3) % 50;
                a.run_quiet(&road, e, &mut ga[e], k);
                for _ in 0..k {
                    b.step_env_random_quiet(&road, e, &mut gb[e]);
                }
            }
        }
        let state = |t: &TrafficBlock| {
            let mut w = Writer::bytes();
            t.save_state(&mut w);
            w.into_bytes()
        };
        assert_eq!(state(&a), state(&b));
        assert_eq!(ga, gb);
        if cfg.traffic.max_vehicles == 6 {
            assert!(a.full.iter().all(|&f| f > 0) && a.queue.dropped.iter().all(|&d| d > 0));
        }
        assert!((0..3).all(|e| a.next_id[e] > 30), "{:?}", a.next_id);
    }
}

#[test]
fn merger_projection_slows_its_follower() {
    let cfg = Config::default();
    let road = Road::new(&cfg);
    let mut t = TrafficBlock::new(&road, 1);
    // One vehicle at −40 m, 29 m/s; merging vehicle at −10 m, 15 m/s.
    t.step_env(&road, 0, None, Some(1.0));
    t.set_vehicle(0, 0, -40.0, 29.0);
    let mut free = t.clone();
    t.step_env(&road, 0, Some(ExtraLeader { d: -10.0, v: 15.0 }), None);
    free.step_env(&road, 0, None, None);
    assert!(t.lane(0).a[0] < -4.0, "{}", t.lane(0).a[0]);
    assert!(free.lane(0).a[0].abs() < 0.5);
    // A merging vehicle behind the traffic vehicle does not affect it.
    let mut behind = free.clone();
    let mut free2 = free.clone();
    behind.step_env(&road, 0, Some(ExtraLeader { d: -60.0, v: 0.0 }), None);
    free2.step_env(&road, 0, None, None);
    assert_eq!(behind.lane(0).v[0], free2.lane(0).v[0]);
}
