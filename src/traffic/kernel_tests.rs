//! Tests of the lane pass (`kernel`, `kernel512`) and its leader plan
//! (`junction`): behaviour on a bare lane, the rules on hand-made scenes,
//! and every build (portable, AVX2, AVX-512) against the slot-by-slot
//! `junction::reference_step`, bit for bit, with a merging vehicle before,
//! on, half past and beyond the junction.

use super::idm::IdmConsts;
use super::junction::{reference_step, FixStore, Fixes, Junction, Plan};
use super::kernel::*;
use super::lane::ExtraLeader;
use crate::rng::{SeedableRng, Xoshiro256PlusPlus};
use crate::traffic::idm::inv_speed;
use crate::traffic::{cpu_has_avx2_fma, cpu_has_avx512};

/// The builds of the pass this CPU can run.
fn isas() -> Vec<Isa> {
    let mut v = vec![Isa::Portable];
    if cpu_has_avx2_fma() {
        v.push(Isa::Avx2);
    }
    if cpu_has_avx512() {
        v.push(Isa::Avx512);
    }
    v
}

/// SUMO's junction on this network (`geometry.junction_*` defaults).
const JUNCTION: Junction = Junction {
    start: -13.65,
    end: 1.71,
    gap_offset: 0.0015827272453,
};

/// A bare lane of `n` vehicles plus padding, stepped `steps` times.
struct Lane {
    d: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    v0: Vec<f64>,
    iv: Vec<f64>,
}

impl Lane {
    fn new(d: &[f64], v: &[f64], v0: &[f64]) -> Self {
        let pad = |x: &[f64]| [x, &[0.0; W][..]].concat();
        Self {
            d: pad(d),
            v: pad(v),
            a: vec![0.0; d.len() + W],
            v0: pad(v0),
            iv: pad(&v0.iter().map(|&x| inv_speed(x)).collect::<Vec<_>>()),
        }
    }
    fn cols(&mut self) -> LaneCols<'_> {
        LaneCols {
            d: &mut self.d,
            v: &mut self.v,
            a: &mut self.a,
            v0: &self.v0,
            inv_v0: &self.iv,
        }
    }
    fn step(&mut self, c: &IdmConsts, n: usize) {
        step_lane(c, Isa::Portable, 5.0, &JUNCTION, self.cols(), n, &[], true);
    }
}

#[test]
fn empty_road_approaches_desired_speed() {
    let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
    let mut l = Lane::new(&[0.0], &[10.0], &[30.0]);
    for _ in 0..600 {
        l.step(&c, 1);
        assert!(l.v[0] <= 30.0 && l.a[0] <= 2.6 + 1e-12);
    }
    assert!((l.v[0] - 30.0).abs() < 0.3, "{}", l.v[0]);
}

#[test]
fn follower_never_hits_stopped_leader() {
    let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
    // Leader stopped at 100 m; follower at 25 m/s from 0 m: emergency braking must suffice.
    let mut l = Lane::new(&[100.0, 0.0], &[0.0, 25.0], &[1e-9, 29.0]);
    for _ in 0..600 {
        l.step(&c, 2);
        let gap = l.d[0] - 5.0 - l.d[1];
        assert!(gap > 0.0, "collision: gap {gap}");
        assert!(l.a[1] >= -9.0 - 1e-9);
    }
    assert!(l.v[1] < 0.5 && l.d[0] - 5.0 - l.d[1] < 5.0);
}

/// The rules of docs/MODEL.md §2 on hand-made scenes, through the reference
/// step and the portable pass: the last vehicle of a later segment binds
/// however far; a merging vehicle on the junction binds every vehicle
/// behind its back (at the shorter gap) and none beside it; on main_out it
/// replaces the vehicle in front as the nearest leader.
#[test]
fn junction_rules_on_hand_made_scenes() {
    let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
    // Speeds after one step of lane (d, v) with merging vehicles `ms`, by
    // the reference and by the pass (which must agree).
    let step = |d: &[f64], v: &[f64], ms: &[ExtraLeader]| {
        let n = d.len();
        let v0 = vec![30.0; n];
        let (mut rd, mut rv, mut ra) = (d.to_vec(), v.to_vec(), vec![0.0; n]);
        reference_step(
            &c, &JUNCTION, 5.0, &mut rd, &mut rv, &mut ra, &v0, n, ms, true,
        );
        let mut l = Lane::new(d, v, &v0);
        step_lane(&c, Isa::Portable, 5.0, &JUNCTION, l.cols(), n, ms, true);
        assert_eq!(&l.v[..n], &rv[..], "pass against reference");
        rv
    };
    let follow = |v: f64, vl: f64, gap: f64| c.finalize(v, 30.0, c.follow_vpos(v, 30.0, vl, gap));
    // A slow last vehicle on :J_1_0 (slot 0, 10 m/s) binds slot 2, 140 m
    // behind, whose own leader (slot 1) is fast and 40 m ahead of it.
    let v = step(&[-5.0, -100.0, -145.0], &[10.0, 30.0, 30.0], &[]);
    assert_eq!(v[2], follow(30.0, 10.0, 135.0));
    assert!(v[2] < follow(30.0, 30.0, 40.0));
    // The same three on main_in only: slot 2 follows slot 1 alone.
    let v = step(&[-20.0, -100.0, -145.0], &[10.0, 30.0, 30.0], &[]);
    assert_eq!(v[2], follow(30.0, 30.0, 40.0));
    // A merging vehicle on :J_0_0 at −5 m: slot 1 (back of the merging
    // vehicle 15 m ahead) brakes for it at the gap less the offset; slot 0
    // beside it (front 2 m behind the merging vehicle's front) does not.
    let m = [ExtraLeader { d: -5.0, v: 5.0 }];
    let v = step(&[-7.0, -25.0], &[20.0, 20.0], &m);
    let gap = (-5.0 - 5.0 - JUNCTION.gap_offset) - -25.0;
    assert_eq!(v[1], follow(20.0, 5.0, gap).min(follow(20.0, 20.0, 13.0)));
    assert_eq!(v[0], c.finalize(20.0, 30.0, c.free_vpos(20.0, 30.0)));
    // Half past the junction end (front 3 m, back −2 m): still a junction
    // leader of slot 0 at −20 m, which also sees it as its nearest route
    // vehicle at the full gap; the smaller junction gap binds.
    let m = [ExtraLeader { d: 3.0, v: 5.0 }];
    let v = step(&[-20.0], &[20.0], &m);
    assert_eq!(
        v[0],
        follow(20.0, 5.0, (3.0 - 5.0 - JUNCTION.gap_offset) - -20.0)
    );
    // Beyond (back at 10 m): only the nearest route vehicle, full gap.
    let m = [ExtraLeader { d: 15.0, v: 5.0 }];
    let v = step(&[-20.0], &[20.0], &m);
    assert_eq!(v[0], follow(20.0, 5.0, 30.0));
    // On main_out between slot 0 (fast, close) and slot 1: the merging
    // vehicle replaces slot 0 as slot 1's leader even though slot 0 alone
    // would brake slot 1 harder.
    let m = [ExtraLeader { d: 40.0, v: 25.0 }];
    let v = step(&[44.0, 10.0], &[2.0, 25.0], &m);
    assert_eq!(v[1], follow(25.0, 25.0, 25.0));
    assert!(v[1] > follow(25.0, 2.0, 29.0));
    // On the ramp it is nobody's leader.
    let m = [ExtraLeader { d: -30.0, v: 0.0 }];
    assert_eq!(step(&[-60.0], &[20.0], &m), step(&[-60.0], &[20.0], &[]));
}

/// Positions of a lane of `n` front first from `front` down, with gaps drawn
/// from `s0 + ds·U`.
fn lane_positions(g: &mut Xoshiro256PlusPlus, n: usize, front: f64, s0: f64, ds: f64) -> Vec<f64> {
    let mut x = front;
    (0..n)
        .map(|_| {
            let d = x;
            x -= s0 + ds * crate::rng::uniform(g);
            d
        })
        .collect()
}

/// Every build of the pass with its plan equals the slot-by-slot
/// `junction::reference_step`, bit for bit, for every lane length around the
/// chunk widths, lanes spread over main_in, the junction and main_out,
/// ordinary, tight and overlapping spacing, and the merging vehicle absent,
/// on the ramp, entering, on the junction, with its back on it past the end,
/// just beyond and far ahead; with `accel` off the accelerations are left as
/// they were.
#[test]
fn every_build_equals_the_reference_step() {
    // SUMO's T = 1 s (the AVX2 pass skips the product v·T) and another;
    // δ = 3 runs the portable pass only.
    for (tau, delta) in [(1.0, 4.0), (1.3, 4.0), (1.0, 3.0)] {
        let p = crate::config::Idm {
            tau,
            delta,
            ..Default::default()
        };
        every_build_equals_the_reference_step_with(IdmConsts::new(&p, 0.1));
    }
}

fn every_build_equals_the_reference_step_with(c: IdmConsts) {
    let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
    let u = |g: &mut Xoshiro256PlusPlus| crate::rng::uniform(g);
    // Where the merging vehicle's front is (None: no merging vehicle).
    let merging: [Option<f64>; 9] = [
        None,
        Some(-40.0),
        Some(-13.65),
        Some(-13.0),
        Some(-5.0),
        Some(1.0),
        Some(4.0),
        Some(6.8),
        Some(60.0),
    ];
    // Slots whose speed differs from the plain pass (vehicle in front only).
    let mut changed = 0;
    let mut planes = 0;
    // Plans with more fixes than they hold (the reference step runs).
    let mut overflows = 0;
    for (n, (s0, ds)) in (1..=41).flat_map(|n| {
        [(7.0, 40.0), (5.2, 5.8), (1.0, 4.5), (0.4, 0.8)]
            .into_iter()
            .map(move |s| (n, s))
    }) {
        for (k, &md) in merging.iter().enumerate() {
            // The lane's front lies ahead of the junction so that the
            // vehicles straddle it; the tight lanes start closer.
            let front = match s0 {
                7.0 => 120.0 + 150.0 * u(&mut g),
                0.4 => 2.0 + 10.0 * u(&mut g),
                _ => 20.0 + 150.0 * u(&mut g),
            };
            let d = lane_positions(&mut g, n, front, s0, ds);
            let v: Vec<f64> = (0..n).map(|_| 29.0 * u(&mut g)).collect();
            let v0: Vec<f64> = (0..n).map(|_| 25.0 + 8.0 * u(&mut g)).collect();
            let ms: Vec<ExtraLeader> = md
                .map(|x| ExtraLeader {
                    d: x + 0.3 * u(&mut g) * (k % 2) as f64,
                    v: if k % 3 == 0 { 2.0 } else { 25.0 * u(&mut g) },
                })
                .into_iter()
                .collect();
            let (mut rd, mut rv, mut ra) = (d.clone(), v.clone(), vec![0.0; n]);
            reference_step(
                &c, &JUNCTION, 5.0, &mut rd, &mut rv, &mut ra, &v0, n, &ms, true,
            );
            let (mut pd, mut pv, mut pa) = (d.clone(), v.clone(), vec![0.0; n]);
            let far = Junction {
                start: 1e6,
                end: 2e6,
                gap_offset: 0.0,
            };
            reference_step(&c, &far, 5.0, &mut pd, &mut pv, &mut pa, &v0, n, &[], true);
            changed += (0..n).filter(|&i| pv[i] != rv[i]).count();
            planes += 1;
            let iv: Vec<f64> = v0.iter().map(|&x| inv_speed(x)).collect();
            let pad = |x: &[f64]| [x, &[0.0; W][..]].concat();
            let mut store = FixStore::uninit();
            let mut fixes = Fixes::new(&mut store);
            let mut plan = Plan::EMPTY;
            plan.make::<true>(
                &c,
                Isa::Portable,
                &JUNCTION,
                5.0,
                &pad(&d),
                &pad(&v),
                &pad(&iv),
                n,
                ms.first().copied(),
                &mut fixes,
            );
            overflows += fixes.overflow as usize;
            for isa in isas() {
                for accel in [true, false] {
                    let mut l = Lane::new(&d, &v, &v0);
                    l.a.fill(-7.25);
                    step_lane(&c, isa, 5.0, &JUNCTION, l.cols(), n, &ms, accel);
                    for i in 0..n {
                        let at = format!("n {n} i {i} m {md:?} {isa:?} accel {accel} d {d:?}");
                        assert_eq!(l.v[i].to_bits(), rv[i].to_bits(), "{at}");
                        assert_eq!(l.d[i].to_bits(), rd[i].to_bits(), "{at}");
                        let a = if accel { ra[i] } else { -7.25 };
                        assert_eq!(l.a[i].to_bits(), a.to_bits(), "{at}");
                    }
                }
            }
        }
    }
    // The junction rules changed many slots' speeds; crowded junctions
    // overflowed some plans.
    assert!(changed > planes / 4, "{changed} of {planes}");
    assert!(overflows > 0);
}

/// The plain pass equals the textbook two-phase step (all plan from the old
/// state behind the vehicle in front, then move) on a road without a
/// junction in reach, for every build.
#[test]
fn chunked_pass_equals_two_phase_step() {
    let c = IdmConsts::new(&crate::config::Idm::default(), 0.1);
    let mut g = Xoshiro256PlusPlus::seed_from_u64(6);
    let far = Junction {
        start: 1e6,
        end: 2e6,
        gap_offset: 0.0,
    };
    let mut negative = 0;
    for n in 1..=41 {
        let d = lane_positions(&mut g, n, 250.0, 5.2, 20.0);
        let v: Vec<f64> = (0..n).map(|_| 29.0 * crate::rng::uniform(&mut g)).collect();
        let v0: Vec<f64> = (0..n)
            .map(|_| 25.0 + 8.0 * crate::rng::uniform(&mut g))
            .collect();
        let vpos: Vec<f64> = (0..n)
            .map(|i| {
                if i == 0 {
                    c.free_vpos(v[0], v0[0])
                } else {
                    c.follow_vpos(v[i], v0[i], v[i - 1], d[i - 1] - 5.0 - d[i])
                }
            })
            .collect();
        negative += (1..n).filter(|&i| vpos[i] == 0.0).count();
        for isa in isas() {
            let mut l = Lane::new(&d, &v, &v0);
            step_lane(&c, isa, 5.0, &far, l.cols(), n, &[], true);
            for i in 0..n {
                let vn = c.finalize(v[i], v0[i], vpos[i]);
                assert_eq!(l.v[i], vn, "n {n} i {i} {isa:?}");
                assert_eq!(l.d[i], d[i] + vn * 0.1, "n {n} i {i} {isa:?}");
                assert_eq!(l.a[i], (vn - v[i]) * (1.0 / 0.1), "n {n} i {i} {isa:?}");
            }
        }
    }
    // Planned speeds below 0 (the vector passes finalise them unclamped).
    assert!(negative >= 10, "{negative}");
}
