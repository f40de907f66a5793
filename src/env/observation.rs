//! The observation of the merging vehicle (docs/MODEL.md §5, paper Eqn. 9).
//!
//! [d_p2, v_p2, d_p1, v_p1, d, v, a, (SOC), d_f1, v_f1, d_f2, v_f2]: the two
//! nearest main-road vehicles ahead of the merging vehicle (or its
//! projection, same d) and the two nearest behind, among those inside the
//! sensing circle. Missing ones are virtual vehicles where the circle meets
//! the main road, at the speed limit with zero acceleration.
//!
//! Network input scaling (fixed, part of the model): d/200 m, v/29.06 m/s,
//! a/4.5 m/s², SOC as is.

use super::geometry::Layout;

/// Scale of distances in the network input \[m].
pub const D_SCALE: f64 = 200.0;
/// Scale of speeds in the network input [m/s].
pub const V_SCALE: f64 = 29.06;
/// Scale of accelerations in the network input [m/s²].
pub const A_SCALE: f64 = 4.5;

/// One observed main-road vehicle (real or virtual).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Neighbour {
    /// Front-bumper distance to the merge point \[m].
    pub d: f64,
    /// Speed [m/s].
    pub v: f64,
    /// Acceleration over the last step [m/s²] (0 for a virtual vehicle).
    pub a: f64,
    /// Identifier of a real vehicle; `None` for a virtual one.
    pub id: Option<u32>,
}

/// The four observed neighbours.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Neighbours {
    pub p2: Neighbour,
    pub p1: Neighbour,
    pub f1: Neighbour,
    pub f2: Neighbour,
}

impl Neighbours {
    /// Bumper-to-bumper gaps \[m] of a merging vehicle at `d_m` to p1 (ahead) and f1
    /// (behind), for vehicles `length` long (docs/MODEL.md §1).
    #[inline]
    pub fn gaps(&self, d_m: f64, length: f64) -> (f64, f64) {
        (self.p1.d - length - d_m, d_m - length - self.f1.d)
    }
}

/// Find the neighbours of a merging vehicle at `d_m` among one road's
/// vehicles (`d` sorted front first, with speeds `v`, accelerations `a`,
/// identifiers `id`). `virtual_v` is the virtual vehicles' speed [m/s].
#[inline(always)]
pub fn neighbours(
    layout: &Layout,
    d_m: f64,
    d: &[f64],
    v: &[f64],
    a: &[f64],
    id: &[u32],
    virtual_v: f64,
) -> Neighbours {
    let k = d.iter().filter(|&&x| x > d_m).count();
    neighbours_from(layout, d_m, k, d, v, a, id, virtual_v)
}

/// [`neighbours`] with the number `k` of vehicles ahead of `d_m` (d > d_m)
/// counted by the caller (the step counts with vector compares,
/// `traffic::scan::count_ahead`; the columns are sorted front first, so the
/// count is where the merging vehicle would stand in the lane).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn neighbours_from(
    layout: &Layout,
    d_m: f64,
    k: usize,
    d: &[f64],
    v: &[f64],
    a: &[f64],
    id: &[u32],
    virtual_v: f64,
) -> Neighbours {
    let (lo, hi) = layout.sensed_interval(d_m);
    // Each neighbour is written field by field into the result, real or
    // virtual: a Neighbour built whole in a temporary by scalar stores and
    // then moved into place by vector copies would stall on store forwarding.
    let mut nb = Neighbours::default();
    let put = |n: &mut Neighbour, i: Option<usize>, x: f64| match i {
        Some(i) => {
            n.d = d[i];
            n.v = v[i];
            n.a = a[i];
            n.id = Some(id[i]);
        }
        None => {
            n.d = x;
            n.v = virtual_v;
            n.a = 0.0;
            n.id = None;
        }
    };
    let ahead = |j: usize| k.checked_sub(j).filter(|&i| d[i] <= hi);
    let behind = |j: usize| Some(k + j - 1).filter(|&i| i < d.len() && d[i] >= lo);
    put(&mut nb.p1, ahead(1), hi);
    put(&mut nb.p2, ahead(2), hi);
    put(&mut nb.f1, behind(1), lo);
    put(&mut nb.f2, behind(2), lo);
    nb
}

/// One observation row (scaled network input) before it is written: the
/// values in front of the SOC slot, the SOC, the values after it.
#[derive(Debug, Clone, Copy)]
pub struct ObsRow {
    head: [f32; 7],
    soc: f32,
    tail: [f32; 4],
}

/// The observation row of a merging vehicle at (`d`, `v`, `a`, `soc`) with
/// neighbours `nb` (see [`put_obs`]).
///
/// The eight distance and speed scalings are two 4-wide divisions (division
/// is correctly rounded, so these equal the scalar quotients bit for bit).
/// Every index is a constant, so the row stays in registers: a row built by
/// scalar stores into memory and copied by vector loads would stall on
/// store forwarding.
#[inline(always)]
pub fn obs_row(nb: &Neighbours, d: f64, v: f64, a: f64, soc: f64) -> ObsRow {
    let ds = [nb.p2.d, nb.p1.d, d, nb.f1.d].map(|x| x / D_SCALE);
    let vs = [nb.p2.v, nb.p1.v, v, nb.f1.v].map(|x| x / V_SCALE);
    ObsRow {
        head: [
            ds[0] as f32,
            vs[0] as f32,
            ds[1] as f32,
            vs[1] as f32,
            ds[2] as f32,
            vs[2] as f32,
            (a / A_SCALE) as f32,
        ],
        soc: soc as f32,
        tail: [
            ds[3] as f32,
            vs[3] as f32,
            (nb.f2.d / D_SCALE) as f32,
            (nb.f2.v / V_SCALE) as f32,
        ],
    }
}

/// Write a row from [`obs_row`] into `out`: 12 values with the SOC, else 11.
#[inline(always)]
pub fn put_obs(row: &ObsRow, out: &mut [f32]) {
    out[..7].copy_from_slice(&row.head);
    if out.len() == 12 {
        out[7] = row.soc;
        out[8..12].copy_from_slice(&row.tail);
    } else {
        out[7..11].copy_from_slice(&row.tail);
    }
}

/// Write one observation row (scaled network input). `soc` is written only
/// when `out` has 12 values.
#[inline]
pub fn write_obs(nb: &Neighbours, d: f64, v: f64, a: f64, soc: f64, out: &mut [f32]) {
    put_obs(&obs_row(nb, d, v, a, soc), out);
}

/// Unscaled view of an observation row (for rule-based policies).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObsView {
    pub d_p2: f64,
    pub v_p2: f64,
    pub d_p1: f64,
    pub v_p1: f64,
    pub d: f64,
    pub v: f64,
    pub a: f64,
    /// NaN when the observation has no SOC.
    pub soc: f64,
    pub d_f1: f64,
    pub v_f1: f64,
    pub d_f2: f64,
    pub v_f2: f64,
}

impl ObsView {
    /// The merging vehicle's speed [m/s] alone from a row (the same value as
    /// `from_row(row).v`, without converting the rest).
    #[inline]
    pub fn speed(row: &[f32]) -> f64 {
        row[5] as f64 * V_SCALE
    }

    /// Undo the scaling of a row of 11 or 12 values.
    pub fn from_row(row: &[f32]) -> Self {
        let d = |i: usize| row[i] as f64 * D_SCALE;
        let v = |i: usize| row[i] as f64 * V_SCALE;
        let (soc, t) = if row.len() == 12 {
            (row[7] as f64, 8)
        } else {
            (f64::NAN, 7)
        };
        Self {
            d_p2: d(0),
            v_p2: v(1),
            d_p1: d(2),
            v_p1: v(3),
            d: d(4),
            v: v(5),
            a: row[6] as f64 * A_SCALE,
            soc,
            d_f1: d(t),
            v_f1: v(t + 1),
            d_f2: d(t + 2),
            v_f2: v(t + 3),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Geometry;
    use glam::DVec2;

    #[test]
    fn virtual_vehicles_on_the_circle() {
        let l = Layout::new(&Geometry::default());
        let nb = neighbours(&l, -100.0, &[], &[], &[], &[], 29.06);
        let p = l.position(-100.0);
        for n in [nb.p1, nb.p2, nb.f1, nb.f2] {
            assert!(n.id.is_none() && n.v == 29.06 && n.a == 0.0);
            assert!(((DVec2::new(n.d, 0.0) - p).length() - 200.0).abs() < 1e-9);
        }
        assert!(nb.p1.d > 0.0 && nb.f1.d < -200.0);
    }

    #[test]
    fn picks_nearest_inside_circle() {
        let l = Layout::new(&Geometry::default());
        let d = [250.0, 80.0, 10.0, -20.0, -90.0, -150.0, -350.0];
        let v = [20.0; 7];
        let a = [0.0; 7];
        let id = [0, 1, 2, 3, 4, 5, 6];
        let nb = neighbours(&l, 0.0, &d, &v, &a, &id, 29.06);
        assert_eq!((nb.p1.id, nb.p2.id), (Some(2), Some(1)));
        assert_eq!((nb.f1.id, nb.f2.id), (Some(3), Some(4)));
        let nb = neighbours(&l, 150.0, &d, &v, &a, &id, 29.06);
        assert_eq!((nb.p1.id, nb.p2.id), (Some(0), None)); // 250 in circle, then virtual at 350
        assert_eq!(nb.p2.d, 350.0);
        let nb = neighbours(&l, -300.0, &d, &v, &a, &id, 29.06);
        assert_eq!(nb.f1.id, Some(6));
        assert_eq!(nb.f2.id, None);
        // Row round trip.
        let mut row = [0f32; 12];
        write_obs(&nb, -300.0, 25.0, -1.0, 0.5, &mut row);
        let o = ObsView::from_row(&row);
        assert!((o.d + 300.0).abs() < 1e-3 && (o.v - 25.0).abs() < 1e-4 && o.soc == 0.5);
        let mut row11 = [0f32; 11];
        write_obs(&nb, -300.0, 25.0, -1.0, 0.5, &mut row11);
        let o11 = ObsView::from_row(&row11);
        assert!(o11.soc.is_nan() && o11.d_f1 == o.d_f1 && o11.v_f2 == o.v_f2);
        // The speed alone is the same value, for both row widths.
        assert_eq!(ObsView::speed(&row).to_bits(), o.v.to_bits());
        assert_eq!(ObsView::speed(&row11).to_bits(), o11.v.to_bits());
    }
}
