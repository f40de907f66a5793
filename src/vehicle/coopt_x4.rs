//! The co-opt vehicle step of four environments at once (docs/MODEL.md §4, paper
//! Eqns. 1–8 and 10): [`Powertrain::step_coopt`] stage by stage over four
//! lanes, for the environment's per-block powertrain pass
//! (`Powertrain::step_batch`).
//!
//! Every stage applies the scalar step's own function to each lane, and a
//! branch of the scalar step becomes a select between both sides (each side
//! computed as the scalar step computes it), so lane j is bit for bit
//! `step_coopt(act[j], v[j], soc[j])` (tested here on specials: NaN and
//! infinite actions, standstill, SOC at its bounds). Written so, the
//! compiler keeps each stage in one vector of four f64, and the division
//! by speed, the battery's square root and division are issued once for
//! all four rows instead of four times.
//!
//! The built-in policies' inverse (`action_for_accel` under co-opt: inverse
//! dynamics, blended-CD split, actions) goes four rows at a time the same
//! way ([`Powertrain::coopt_actions_for_accel_x4`]).
//!
//! `split_coopt`'s clamps and selects are written out here stage by stage
//! rather than called per lane: called per lane (with `finish`), the compiler
//! keeps the square root scalar and the step executes more instructions than
//! the one-row version (1.892 against 1.844 G for `bench env --envs 256
//! --steps 800000`; 1.825 G as written). The bit-for-bit test keeps the copy
//! equal to `split_coopt`.

use super::{PowerStep, Powertrain, Split};
use crate::vehicle::energy_management::{action_to_range, range_to_action};

impl Powertrain {
    /// [`Powertrain::step_coopt`] of four rows at once. Each stage is the
    /// scalar step's own function applied lane by lane (branches become
    /// selects), so lane j is bit for bit `step_coopt(act[j], v[j], soc[j])`
    /// (tested); written so, the stages vectorise across the four rows and
    /// their divisions and square roots are issued once for all four.
    #[inline(always)]
    pub fn step_coopt_x4(&self, act: [[f32; 2]; 4], v: [f64; 4], soc: [f64; 4]) -> [PowerStep; 4] {
        use std::array::from_fn as lanes;
        let (cb_lo, cb_hi) = self.p_cb_range();
        // split_coopt, stage by stage.
        let p_eng: [f64; 4] = lanes(|j| action_to_range(act[j][0], 0.0, self.p_eng_max));
        let p_cb: [f64; 4] = lanes(|j| action_to_range(act[j][1], cb_lo, cb_hi));
        let p_eng: [f64; 4] = lanes(|j| p_eng[j].max(0.0).min(self.p_eng_max));
        let p_cb: [f64; 4] = lanes(|j| p_cb[j].max(cb_lo).min(cb_hi));
        let drive: [bool; 4] = lanes(|j| p_cb[j] >= 0.0);
        let p_mg: [f64; 4] = lanes(|j| {
            let (up, down) = (p_cb[j].min(self.p_mg_max), p_cb[j].max(self.p_mg_min));
            if drive[j] {
                up
            } else {
                down
            }
        });
        let p_fbk: [f64; 4] = lanes(|j| {
            let brake = (p_cb[j] - p_mg[j]).max(self.p_brk_min);
            if drive[j] {
                0.0
            } else {
                brake
            }
        });
        let p_d: [f64; 4] = lanes(|j| p_eng[j] + p_mg[j] + p_fbk[j]);
        let p_b: [f64; 4] = lanes(|j| self.battery_power(p_mg[j]));
        // finish, stage by stage.
        let fuel_rate: [f64; 4] = lanes(|j| self.fuel_rate(p_eng[j]));
        let soc_rate: [f64; 4] = lanes(|j| self.soc_rate(soc[j], p_b[j]));
        let accel: [f64; 4] = lanes(|j| self.accel(v[j], p_d[j]));
        let soc_new: [f64; 4] = lanes(|j| self.soc_next(soc[j], soc_rate[j]));
        let cost_fuel: [f64; 4] = lanes(|j| self.cost_fuel(fuel_rate[j]));
        let cost_elec: [f64; 4] = lanes(|j| self.cost_elec(p_b[j]));
        lanes(|j| PowerStep {
            split: Split {
                p_d: p_d[j],
                p_eng: p_eng[j],
                p_mg: p_mg[j],
                p_fbk: p_fbk[j],
                p_b: p_b[j],
            },
            accel: accel[j],
            fuel_rate: fuel_rate[j],
            soc_rate: soc_rate[j],
            soc_new: soc_new[j],
            cost_fuel: cost_fuel[j],
            cost_elec: cost_elec[j],
            saturated: false,
            accel_demand: f64::NAN,
        })
    }
}

impl Powertrain {
    /// [`Powertrain::action_for_accel`] under co-opt for four rows at once:
    /// the actions that realise accelerations `a` [m/s²] at speeds `v` [m/s].
    /// Stage by stage as in the scalar path (`inverse_power`, then
    /// `split_blended_cd`'s three cases as selects), so lane j is bit for bit
    /// `action_for_accel(CoOpt, v[j], a[j])` (tested).
    #[inline(always)]
    pub fn coopt_actions_for_accel_x4(&self, v: [f64; 4], a: [f64; 4]) -> [[f32; 2]; 4] {
        use std::array::from_fn as lanes;
        // inverse_power.
        let wheel: [f64; 4] =
            lanes(|j| (self.mass * a[j] + self.resistance(v[j])) * self.guarded_speed(v[j]));
        let p: [f64; 4] = lanes(|j| {
            let (out, back) = (wheel[j] * self.inv_eta_t, wheel[j] * self.eta_t);
            if wheel[j] >= 0.0 {
                out
            } else {
                back
            }
        });
        // split_blended_cd: electric (P_d ≤ P_mg,max; motor when P_d ≥ 0,
        // else regeneration and friction braking) or hybrid.
        let (lo, hi) = self.p_d_range();
        let p_d: [f64; 4] = lanes(|j| p[j].max(lo).min(hi));
        let electric: [bool; 4] = lanes(|j| p_d[j] <= self.p_mg_max);
        let motor: [bool; 4] = lanes(|j| p_d[j] >= 0.0);
        let p_eng: [f64; 4] = lanes(|j| {
            let hybrid = p_d[j].min(self.p_eng_max);
            if electric[j] {
                0.0
            } else {
                hybrid
            }
        });
        let p_mg: [f64; 4] = lanes(|j| {
            let regen = p_d[j].max(self.p_mg_min);
            let hybrid = (p_d[j] - p_eng[j]).min(self.p_mg_max);
            let electric_mg = if motor[j] { p_d[j] } else { regen };
            if electric[j] {
                electric_mg
            } else {
                hybrid
            }
        });
        let p_fbk: [f64; 4] = lanes(|j| {
            let brake = (p_d[j] - p_mg[j]).max(self.p_brk_min);
            if electric[j] && !motor[j] {
                brake
            } else {
                0.0
            }
        });
        let (cb_lo, cb_hi) = self.p_cb_range();
        lanes(|j| {
            [
                range_to_action(p_eng[j], 0.0, self.p_eng_max),
                range_to_action(p_mg[j] + p_fbk[j], cb_lo, cb_hi),
            ]
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::Phev;

    /// Every field of a step as bits (NaN payloads and signed zeros included).
    pub(crate) fn bits(s: &PowerStep) -> [u64; 13] {
        let p = s.split;
        [
            p.p_d,
            p.p_eng,
            p.p_mg,
            p.p_fbk,
            p.p_b,
            s.accel,
            s.fuel_rate,
            s.soc_rate,
            s.soc_new,
            s.cost_fuel,
            s.cost_elec,
            s.accel_demand,
            s.saturated as u8 as f64,
        ]
        .map(f64::to_bits)
    }

    #[test]
    fn coopt_actions_for_accel_four_lanes_are_the_scalar_path_bit_for_bit() {
        use crate::rng::{uniform, SeedableRng, Xoshiro256PlusPlus};
        use crate::Approach;
        let pt = Powertrain::new(&Phev::default(), 0.1).unwrap();
        let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
        // Demands in every case of the split (hard braking, regeneration,
        // ±0, motor only, the hybrid range, beyond the limits); speeds from
        // standstill (below the division's floor) to fast.
        let accel = |g: &mut Xoshiro256PlusPlus| match (uniform(g) * 8.0) as u32 {
            0 => 0.0,
            1 => -0.0,
            2 => [-20.0, 20.0, -4.5, 2.6][(uniform(g) * 4.0) as usize],
            _ => uniform(g) * 12.0 - 6.0,
        };
        let mut cases = [0usize; 4];
        for _ in 0..20_000 {
            let v: [f64; 4] = std::array::from_fn(|_| match (uniform(&mut g) * 6.0) as u32 {
                0 => 0.0,
                1 => uniform(&mut g) * 0.5,
                _ => uniform(&mut g) * 35.0,
            });
            let a: [f64; 4] = std::array::from_fn(|_| accel(&mut g));
            let got = pt.coopt_actions_for_accel_x4(v, a);
            for j in 0..4 {
                let mut want = [0f32; 2];
                pt.action_for_accel(Approach::CoOpt, v[j], a[j], &mut want);
                assert_eq!(
                    got[j].map(f32::to_bits),
                    want.map(f32::to_bits),
                    "lane {j}: v {} a {}",
                    v[j],
                    a[j]
                );
                let s = pt.split_blended_cd(pt.inverse_power(v[j], a[j]));
                cases[match (s.p_eng > 0.0, s.p_fbk < 0.0, s.p_mg < 0.0) {
                    (true, ..) => 0,
                    (_, true, _) => 1,
                    (_, _, true) => 2,
                    _ => 3,
                }] += 1;
            }
        }
        // Every case of the split was exercised (hybrid, friction braking,
        // regeneration only, motor only).
        assert!(cases.iter().all(|&c| c > 100), "{cases:?}");
    }

    #[test]
    fn coopt_four_lanes_are_the_scalar_step_bit_for_bit() {
        use crate::rng::{uniform, SeedableRng, Xoshiro256PlusPlus};
        let pt = Powertrain::new(&Phev::default(), 0.1).unwrap();
        let mut g = Xoshiro256PlusPlus::seed_from_u64(3);
        // Actions inside and outside [−1, 1], the endpoints, ±0, NaN and
        // ±∞; speeds from standstill (below the division's floor) to fast;
        // SOC across [0, 1] and at its ends (clamping).
        let special = [
            -1.0,
            1.0,
            0.0,
            -0.0,
            1.5,
            -7.0,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
        ];
        let act = |g: &mut Xoshiro256PlusPlus| {
            if uniform(g) < 0.2 {
                special[(uniform(g) * special.len() as f64) as usize]
            } else {
                (uniform(g) * 2.4 - 1.2) as f32
            }
        };
        for _ in 0..5000 {
            let a: [[f32; 2]; 4] = std::array::from_fn(|_| [act(&mut g), act(&mut g)]);
            let v: [f64; 4] = std::array::from_fn(|_| match (uniform(&mut g) * 6.0) as u32 {
                0 => 0.0,
                1 => uniform(&mut g) * 0.5,
                _ => uniform(&mut g) * 35.0,
            });
            let soc: [f64; 4] = std::array::from_fn(|_| match (uniform(&mut g) * 8.0) as u32 {
                0 => 0.0,
                1 => 1.0,
                _ => uniform(&mut g),
            });
            let got = pt.step_coopt_x4(a, v, soc);
            for j in 0..4 {
                let want = pt.step_coopt(&a[j], v[j], soc[j]);
                assert_eq!(
                    bits(&got[j]),
                    bits(&want),
                    "lane {j}: {:?} v {} soc {}",
                    a[j],
                    v[j],
                    soc[j]
                );
            }
        }
    }
}
