//! Tests of the lane pass (`kernel`, `kernel512`): behaviour on a bare
//! lane, and every build (portable, AVX2, AVX-512) against the textbook
//! two-phase step, bit for bit.

use super::idm::IdmConsts;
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
        step_lane(c, Isa::Portable, 5.0, self.cols(), n, None, true);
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

/// The chunked back-to-front pass equals the textbook two-phase step
/// (all plan from the old state, then all move), for every lane length
/// around the chunk width, with and without the extra leader.
#[test]
fn chunked_pass_equals_two_phase_step() {
    // SUMO's T = 1 s (the AVX2 pass skips the product v·T) and another.
    for tau in [1.0, 1.3] {
        let p = crate::config::Idm {
            tau,
            ..Default::default()
        };
        chunked_pass_equals_two_phase_step_with(IdmConsts::new(&p, 0.1));
    }
}

fn chunked_pass_equals_two_phase_step_with(c: IdmConsts) {
    let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
    let mut bound = 0;
    // Planned speeds below 0 (the AVX2 pass finalises them unclamped).
    let mut negative = 0;
    // Ordinary spacing, and tight spacing (gaps of 0.2–6 m: hard braking).
    // 1..=13 around the four-wide chunks; up to 41 for two-, three- and
    // four-chunk eight-wide passes with every remainder of four-wide ones.
    for (n, (s0, ds)) in (1..=41).flat_map(|n| [(n, (7.0, 40.0)), (n, (5.2, 5.8))]) {
        for with_extra in [false, true] {
            let mut d = vec![0.0; n];
            let mut x = 250.0;
            for di in d.iter_mut() {
                *di = x;
                x -= s0 + ds * crate::rng::uniform(&mut g);
            }
            let v: Vec<f64> = (0..n).map(|_| 29.0 * crate::rng::uniform(&mut g)).collect();
            let v0: Vec<f64> = (0..n)
                .map(|_| 25.0 + 8.0 * crate::rng::uniform(&mut g))
                .collect();
            let extra = with_extra.then(|| ExtraLeader {
                d: (d[n / 2] + d[n - 1]) / 2.0 - 1.0,
                v: 3.0,
            });
            // Reference: plan all from the old state, then move.
            let mut vpos: Vec<f64> = (0..n)
                .map(|i| {
                    if i == 0 {
                        c.free_vpos(v[0], v0[0])
                    } else {
                        c.follow_vpos(v[i], v0[i], v[i - 1], d[i - 1] - 5.0 - d[i])
                    }
                })
                .collect();
            negative += (1..n).filter(|&i| vpos[i] == 0.0).count();
            if let Some(m) = extra {
                if let Some(i) = d.iter().position(|&di| di < m.d) {
                    if i == 0 || d[i - 1] > m.d {
                        let vp = c.follow_vpos(v[i], v0[i], m.v, m.d - 5.0 - d[i]);
                        bound += (vp < vpos[i]) as usize;
                        vpos[i] = vpos[i].min(vp);
                    }
                }
            }
            let vn: Vec<f64> = (0..n).map(|i| c.finalize(v[i], v0[i], vpos[i])).collect();
            // Every build the CPU has (portable, AVX2, AVX-512). With
            // `accel` off, the same positions and speeds and the
            // accelerations left as they were (a sentinel here).
            for isa in isas() {
                for accel in [true, false] {
                    let mut l = Lane::new(&d, &v, &v0);
                    l.a.fill(-7.25);
                    step_lane(&c, isa, 5.0, l.cols(), n, extra, accel);
                    for i in 0..n {
                        let at = format!("n {n} i {i} extra {with_extra} {isa:?} {accel}");
                        assert_eq!(l.v[i], vn[i], "{at}");
                        assert_eq!(l.d[i], d[i] + vn[i] * 0.1, "{at}");
                        let a = if accel {
                            (vn[i] - v[i]) * (1.0 / 0.1)
                        } else {
                            -7.25
                        };
                        assert_eq!(l.a[i], a, "{at}");
                    }
                }
            }
        }
    }
    // The extra leader bound (lowered the plan) in most lanes.
    assert!(bound >= 10, "{bound}");
    assert!(negative >= 10, "{negative}");
}
