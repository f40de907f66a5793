//! Recorded merging vehicles for the traffic replay (docs/MODEL.md §2; `batchsim
//! traffic --ego`): each follows its recorded states exactly, and the main-road
//! vehicles react to it by the engine's rules (`junction`).
//!
//! A trajectories CSV (plain or gzip, told apart by its first bytes) needs the
//! columns `t` \[s], `id`, `d` \[m] and `v` [m/s]; where it has an `ego` column,
//! only its rows with `ego = 1` are merging vehicles (SUMO's
//! `merge_trajectories.csv.gz`), else every row is. Optional `a` [m/s²] and
//! `v_des` [m/s] are carried to the output. A merging vehicle appears at its
//! first row and stays for consecutive steps up to its last; it takes part in
//! the traffic step from one recorded state to the next, as the old state
//! (SUMO removes a vehicle before the step after its last row).

use super::lane::ExtraLeader;
use super::replay::{csv_parts, need_column};
use crate::error::{Error, Result};
use std::io::Read;
use std::path::Path;

/// One recorded merging vehicle: its states at consecutive steps.
#[derive(Debug, Clone, PartialEq)]
pub struct EgoTrack {
    pub name: String,
    /// Step of the first state (its time / Δt, rounded).
    pub first: u64,
    /// Front-bumper positions \[m], one per step from `first`.
    pub d: Vec<f64>,
    /// Speeds [m/s].
    pub v: Vec<f64>,
    /// Accelerations [m/s²] as recorded (NaN where the file has none).
    pub a: Vec<f64>,
    /// Desired speed [m/s] as recorded (NaN where the file has none).
    pub v_des: f64,
}

impl EgoTrack {
    /// Step of the last state.
    pub fn last(&self) -> u64 {
        self.first + self.d.len() as u64 - 1
    }

    /// The state at step `k`, if recorded.
    pub fn at(&self, k: u64) -> Option<usize> {
        k.checked_sub(self.first)
            .map(|i| i as usize)
            .filter(|&i| i < self.d.len())
    }
}

/// Bytes [`read_egos`] takes for the file at `path` (for the memory check
/// before it is read): the file, its text (a gzip file's size field, the
/// text's length modulo 4 GiB, read from its last four bytes) and the tracks
/// (at most the text again).
pub fn ego_bytes_for(path: &Path) -> Result<u64> {
    use std::io::{Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let len = f.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut magic = [0u8; 2];
    let gz = len >= 18 && f.read_exact(&mut magic).is_ok() && magic == [0x1f, 0x8b];
    let text = if gz {
        let mut size = [0u8; 4];
        f.seek(SeekFrom::End(-4)).map_err(|e| Error::io(path, e))?;
        f.read_exact(&mut size).map_err(|e| Error::io(path, e))?;
        u64::from(u32::from_le_bytes(size)).max(len)
    } else {
        len
    };
    Ok(len.saturating_add(text.saturating_mul(2)))
}

/// What a trajectories file must fit: the step `dt` \[s] its times are a
/// multiple of, and the road's span of positions `d_min..=d_max` \[m] (the
/// ramp's start to the main road's end).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub dt: f64,
    pub d_min: f64,
    pub d_max: f64,
}

impl Frame {
    /// The frame of a config: `run.dt`, `−geometry.ramp_length` and
    /// `geometry.main_end`.
    pub fn of(cfg: &crate::config::Config) -> Self {
        Self {
            dt: cfg.run.dt,
            d_min: -cfg.geometry.ramp_length,
            d_max: cfg.geometry.main_end,
        }
    }
}

/// Read the merging vehicles of a trajectories CSV, plain or gzip; errors
/// name the file, the line and the column.
pub fn read_egos(path: &Path, frame: Frame) -> Result<Vec<EgoTrack>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut s = String::new();
        flate2::read::GzDecoder::new(&bytes[..])
            .read_to_string(&mut s)
            .map_err(|e| Error::io(path, e))?;
        s
    } else {
        String::from_utf8(bytes)
            .map_err(|e| Error::Input(format!("{}: not UTF-8 text or gzip: {e}", path.display())))?
    };
    parse_egos(&text, &path.display().to_string(), frame)
}

/// Parse trajectories CSV text (`origin` names it in errors) into merging
/// vehicles, in the order of their first rows.
pub fn parse_egos(text: &str, origin: &str, frame: Frame) -> Result<Vec<EgoTrack>> {
    let dt = frame.dt;
    let (cols, lines) = csv_parts(text, origin)?;
    let find = |name: &str| cols.iter().position(|c| *c == name);
    let need = |name: &str| need_column(&cols, name, "t, id, d, v", origin);
    let (ct, ci, cd, cv) = (need("t")?, need("id")?, need("d")?, need("v")?);
    let (ce, ca, cw) = (find("ego"), find("a"), find("v_des"));
    let mut tracks: Vec<EgoTrack> = Vec::new();
    let mut index = std::collections::HashMap::new();
    for (ln, line) in lines {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let at = |msg: String| Error::Input(format!("{origin}: line {}: {msg}", ln + 1));
        let get = |c: usize, name: &str| {
            f.get(c)
                .copied()
                .ok_or_else(|| at(format!("column `{name}` is missing")))
        };
        if let Some(c) = ce {
            if get(c, "ego")? != "1" {
                continue;
            }
        }
        let num = |c: usize, name: &str| -> Result<f64> {
            let s = get(c, name)?;
            s.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    at(format!(
                        "column `{name}`: cannot parse {s:?} as a finite number"
                    ))
                })
        };
        let opt = |c: Option<usize>, name: &str| -> Result<f64> {
            match c.map(|c| get(c, name)) {
                Some(Ok(s)) if !s.is_empty() => num(c.unwrap(), name),
                Some(Err(e)) => Err(e),
                _ => Ok(f64::NAN),
            }
        };
        let t = num(ct, "t")?;
        if t < 0.0 {
            return Err(at(format!("column `t`: need t ≥ 0, got {t}")));
        }
        let k = (t / dt).round() as u64;
        if (t - k as f64 * dt).abs() > 1e-6 * dt.max(1.0) {
            return Err(at(format!(
                "column `t`: {t} is not a multiple of the step run.dt = {dt} s"
            )));
        }
        let name = get(ci, "id")?.to_string();
        let (d, v, a, v_des) = (
            num(cd, "d")?,
            num(cv, "v")?,
            opt(ca, "a")?,
            opt(cw, "v_des")?,
        );
        if v < 0.0 {
            return Err(at(format!("column `v`: need v ≥ 0, got {v}")));
        }
        if !(frame.d_min..=frame.d_max).contains(&d) {
            return Err(at(format!(
                "column `d`: need {} ≤ d ≤ {} m (the ramp's start −geometry.ramp_length \
                 to geometry.main_end), got {d}",
                frame.d_min, frame.d_max
            )));
        }
        let i = *index.entry(name.clone()).or_insert_with(|| {
            tracks.push(EgoTrack {
                name: name.clone(),
                first: k,
                d: Vec::new(),
                v: Vec::new(),
                a: Vec::new(),
                v_des,
            });
            tracks.len() - 1
        });
        let tr = &mut tracks[i];
        let want = tr.first + tr.d.len() as u64;
        if k != want {
            return Err(at(format!(
                "`{name}` at t = {t}: its rows must be consecutive steps of {dt} s (expected t = {})",
                want as f64 * dt
            )));
        }
        tr.d.push(d);
        tr.v.push(v);
        tr.a.push(a);
    }
    if tracks.is_empty() {
        let rows = if ce.is_some() {
            "no row with ego = 1"
        } else {
            "no data row"
        };
        return Err(Error::Input(format!(
            "{origin}: no merging vehicle ({rows})"
        )));
    }
    Ok(tracks)
}

/// The merging vehicles taking part in the traffic step that ends at step
/// `k`, each at its old state (step k − 1), from `junction_start` on (on the
/// ramp before it they lead nobody): appended to `out` (cleared first).
pub fn active(tracks: &[EgoTrack], k: u64, junction_start: f64, out: &mut Vec<ExtraLeader>) {
    out.clear();
    let Some(prev) = k.checked_sub(1) else {
        return;
    };
    for tr in tracks {
        if let (Some(i), Some(_)) = (tr.at(prev), tr.at(k)) {
            if tr.d[i] >= junction_start {
                out.push(ExtraLeader {
                    d: tr.d[i],
                    v: tr.v[i],
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default network's frame.
    const F: Frame = Frame {
        dt: 0.1,
        d_min: -250.0,
        d_max: 300.0,
    };

    #[test]
    fn off_grid_times_and_files_without_merging_vehicles_are_refused() {
        let e = parse_egos("t,id,d,v\n0.55,ego.1,-100,24\n", "f.csv", F).unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("line 2") && m.contains("0.55") && m.contains("multiple"),
            "{m}"
        );
        let e = parse_egos("t,id,d,v,ego\n0.5,main.0,-500,29,0\n", "f.csv", F).unwrap_err();
        assert!(e.to_string().contains("no row with ego = 1"), "{e}");
        let e = parse_egos("t,id,d,v\n", "f.csv", F).unwrap_err();
        assert!(e.to_string().contains("no data row"), "{e}");
        // SUMO's times in decimal text are on the grid within rounding.
        parse_egos("t,id,d,v\n0.30000000000000004,ego.1,-100,24\n", "f.csv", F).unwrap();
    }

    #[test]
    fn egos_from_rows_marked_or_all() {
        let csv = "t,id,d,v,ego\n0.5,main.0,-500,29,0\n0.5,ego.1,-100,24,1\n0.6,ego.1,-97.6,24,1\n";
        let e = parse_egos(csv, "f.csv", F).unwrap();
        assert_eq!(e.len(), 1);
        assert_eq!(
            (e[0].name.as_str(), e[0].first, e[0].last()),
            ("ego.1", 5, 6)
        );
        assert_eq!(e[0].d, vec![-100.0, -97.6]);
        assert!(e[0].a[0].is_nan() && e[0].v_des.is_nan());
        // Without the column every row is a merging vehicle.
        let e = parse_egos("t,id,d,v,a\n1.0,x,-10,20,0.5\n", "f.csv", F).unwrap();
        assert_eq!((e[0].first, e[0].a[0]), (10, 0.5));
        let mut out = Vec::new();
        active(&e, 10, -13.65, &mut out);
        assert!(out.is_empty(), "a single state takes part in no step");
    }

    #[test]
    fn bad_egos_name_line_and_column() {
        let m = parse_egos("t,id,d\n", "f.csv", F).unwrap_err().to_string();
        assert!(m.contains("f.csv") && m.contains("`v`"), "{m}");
        let m = parse_egos("t,id,d,v\n0.1,e,x,1\n", "f.csv", F)
            .unwrap_err()
            .to_string();
        assert!(m.contains("line 2") && m.contains("`d`"), "{m}");
        let m = parse_egos("t,id,d,v\n0.1,e,1,1\n0.3,e,2,1\n", "f.csv", F)
            .unwrap_err()
            .to_string();
        assert!(m.contains("line 3") && m.contains("consecutive"), "{m}");
        for d in ["-250.5", "300.01", "1000000000000"] {
            let m = parse_egos(&format!("t,id,d,v\n0.1,e,{d},1\n"), "f.csv", F)
                .unwrap_err()
                .to_string();
            assert!(
                m.contains("line 2") && m.contains("`d`") && m.contains(d),
                "{m}"
            );
        }
        for d in ["-250", "300"] {
            parse_egos(&format!("t,id,d,v\n0.1,e,{d},1\n"), "f.csv", F).unwrap();
        }
    }
}
