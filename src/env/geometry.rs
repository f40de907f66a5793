//! Road geometry of the merge (docs/MODEL.md §1): the 15° on-ramp, the junction,
//! the control zone and the 200 m sensing circle.
//!
//! A ramp vehicle at distance d < 0 to the merge point sits at
//! (d·cos 15°, d·sin 15°); on the main road (d ≥ 0) at (d, 0). A main-road
//! vehicle at (d_i, 0) is sensed when it lies inside the circle of radius R
//! around the merging vehicle, i.e. |d_i − x_m| ≤ h with the half-chord
//! h = sqrt(R² − y_m²); virtual vehicles sit at x_m ± h.

use crate::config::Geometry;
use glam::DVec2;

/// Geometry constants derived once from [`Geometry`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    /// Unit vector along the ramp towards the merge point (cos 15°, sin 15°).
    pub ramp_dir: DVec2,
    /// Junction entry \[m] (`geometry.junction_start`): from d ≥ this the
    /// merging vehicle takes part in the traffic step (`traffic::junction`
    /// decides whom it leads) and the collision rule applies.
    pub junction_start: f64,
    /// Sensing radius R \[m].
    pub radius: f64,
    /// Vehicle length \[m].
    pub length: f64,
    /// Episode start position \[m].
    pub start_d: f64,
    /// Success position \[m].
    pub success_d: f64,
}

impl Layout {
    pub fn new(g: &Geometry) -> Self {
        let a = g.ramp_angle_deg.to_radians();
        Self {
            ramp_dir: DVec2::new(a.cos(), a.sin()),
            junction_start: g.junction_start,
            radius: g.sensing_radius,
            length: g.vehicle_length,
            start_d: g.start_d,
            success_d: g.success_d,
        }
    }

    /// 2-D position of the merging vehicle at distance `d` to the merge point.
    #[inline]
    pub fn position(&self, d: f64) -> DVec2 {
        if d < 0.0 {
            self.ramp_dir * d
        } else {
            DVec2::new(d, 0.0)
        }
    }

    /// The stretch of the main road inside the sensing circle, [lo, hi] in d.
    #[inline]
    pub fn sensed_interval(&self, d: f64) -> (f64, f64) {
        let p = self.position(d);
        let h = (self.radius * self.radius - p.y * p.y).max(0.0).sqrt();
        (p.x - h, p.x + h)
    }

    /// True while the merging vehicle (or its projection) interacts with
    /// main-road traffic: its front in the junction or beyond.
    #[inline]
    pub fn interacts(&self, d: f64) -> bool {
        d >= self.junction_start
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_position_and_circle() {
        let l = Layout::new(&Geometry::default());
        let p = l.position(-100.0);
        assert!((p.length() - 100.0).abs() < 1e-12);
        assert!((p.y / p.x - 15f64.to_radians().tan()).abs() < 1e-12);
        let (lo, hi) = l.sensed_interval(-100.0);
        // Both ends of the chord lie on the circle.
        for x in [lo, hi] {
            assert!(((DVec2::new(x, 0.0) - p).length() - 200.0).abs() < 1e-9);
        }
        assert_eq!(l.sensed_interval(50.0), (-150.0, 250.0));
        // SUMO's junction starts at d = −13.65 (docs/MODEL.md §1).
        assert!(!l.interacts(-13.66) && l.interacts(-13.65) && l.interacts(3.0));
    }
}
