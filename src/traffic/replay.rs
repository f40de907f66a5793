//! Traffic alone, one road: SUMO arrivals in, SUMO-style trajectories out
//! (docs/MODEL.md §2; `batchsim traffic`), optionally among recorded merging
//! vehicles (`ego_replay`).
//!
//! An arrivals file lists each vehicle's `id`, `t_created` \[s] and
//! `speed_factor` (SUMO's `arrivals.csv`; other columns are ignored).
//! Queueing and insertion are simulated, not copied from `t_depart`. The
//! trajectory rows use SUMO's column names: `t,id,d,v,a,speed_factor,v_des,
//! leader,leader_gap` (the leader is the vehicle ahead in the lane), and
//! `ego` (1 on a merging vehicle's rows) when merging vehicles are replayed.

use super::ego_replay::{active, EgoTrack};
use super::lane::{Road, TrafficBlock};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::rng::Xoshiro256PlusPlus;
use std::io::Write;
use std::path::Path;

/// One created vehicle of an arrivals file.
#[derive(Debug, Clone, PartialEq)]
pub struct Arrival {
    pub name: String,
    /// Creation time \[s].
    pub t_created: f64,
    /// Speed factor f; desired speed = limit·f.
    pub speed_factor: f64,
}

/// Bytes [`read_arrivals`] and [`simulate`] take for an arrivals file of
/// `file_len` bytes and `rows` lines: the text, the names (at most the
/// text again), and per row an [`Arrival`] and an insertion step.
pub fn replay_bytes_for(file_len: u64, rows: u64) -> u64 {
    let per_row = (std::mem::size_of::<Arrival>() + std::mem::size_of::<u64>()) as u64;
    file_len
        .saturating_mul(2)
        .saturating_add(rows.saturating_mul(per_row))
}

/// The size and line count of the file at `path`, read in pieces (for the
/// memory check before [`read_arrivals`] reads it whole).
pub fn file_lines(path: &Path) -> Result<(u64, u64)> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let (mut len, mut lines) = (0u64, 0u64);
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let k = f.read(&mut buf).map_err(|e| Error::io(path, e))?;
        if k == 0 {
            return Ok((len, lines + 1));
        }
        len += k as u64;
        lines += buf[..k].iter().filter(|&&b| b == b'\n').count() as u64;
    }
}

/// Read an arrivals CSV; errors name the file, line and column.
pub fn read_arrivals(path: &Path) -> Result<Vec<Arrival>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_arrivals(&text, &path.display().to_string())
}

/// A CSV text's header columns (trimmed) and its other non-empty lines,
/// each with its 0-based line number; an empty text is an error naming
/// `origin`.
pub(super) fn csv_parts<'a>(
    text: &'a str,
    origin: &str,
) -> Result<(Vec<&'a str>, impl Iterator<Item = (usize, &'a str)>)> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines
        .next()
        .ok_or_else(|| Error::Input(format!("{origin}: empty file, expected a CSV header")))?;
    Ok((header.split(',').map(str::trim).collect(), lines))
}

/// The index of column `name` in `cols`, or an error saying which columns
/// the file needs (`need`) and which it has.
pub(super) fn need_column(cols: &[&str], name: &str, need: &str, origin: &str) -> Result<usize> {
    cols.iter().position(|c| *c == name).ok_or_else(|| {
        Error::Input(format!(
            "{origin}: line 1: missing column `{name}` (need {need}; found {})",
            cols.join(", ")
        ))
    })
}

/// The largest speed factor an arrivals file may give: SUMO's factors lie
/// near 1 (the study's between 0.85 and 1.15); 10 leaves room for any
/// variation.
pub const MAX_SPEED_FACTOR: f64 = 10.0;

/// Parse arrivals CSV text (`origin` names it in errors): one row per
/// vehicle, ids unique, creation times in order.
pub fn parse_arrivals(text: &str, origin: &str) -> Result<Vec<Arrival>> {
    let (cols, lines) = csv_parts(text, origin)?;
    let find = |name: &str| need_column(&cols, name, "id, t_created, speed_factor", origin);
    let (ci, ct, cf) = (find("id")?, find("t_created")?, find("speed_factor")?);
    let mut out: Vec<Arrival> = Vec::new();
    let mut lines_of: std::collections::HashMap<String, usize> = Default::default();
    for (ln, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() > cols.len() {
            return Err(Error::Input(format!(
                "{origin}: line {}: {} fields, but the header names {} columns",
                ln + 1,
                fields.len(),
                cols.len()
            )));
        }
        let get = |c: usize, name: &str| {
            fields.get(c).copied().ok_or_else(|| {
                Error::Input(format!(
                    "{origin}: line {}: column `{name}` is missing",
                    ln + 1
                ))
            })
        };
        let num = |c: usize, name: &str| -> Result<f64> {
            let s = get(c, name)?;
            s.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    Error::Input(format!(
                        "{origin}: line {}: column `{name}`: cannot parse {s:?} as a finite number",
                        ln + 1
                    ))
                })
        };
        let a = Arrival {
            name: get(ci, "id")?.to_string(),
            t_created: num(ct, "t_created")?,
            speed_factor: num(cf, "speed_factor")?,
        };
        if a.t_created < 0.0 || !(a.speed_factor > 0.0 && a.speed_factor <= MAX_SPEED_FACTOR) {
            return Err(Error::Input(format!(
                "{origin}: line {}: need t_created ≥ 0 and speed_factor in (0, \
                 {MAX_SPEED_FACTOR}], got {} and {}",
                ln + 1,
                a.t_created,
                a.speed_factor
            )));
        }
        if let Some(first) = lines_of.insert(a.name.clone(), ln + 1) {
            return Err(Error::Input(format!(
                "{origin}: line {}: id {:?} is already on line {first}",
                ln + 1,
                a.name
            )));
        }
        if let Some(prev) = out.last() {
            let prev: &Arrival = prev;
            if a.t_created < prev.t_created {
                return Err(Error::Input(format!(
                    "{origin}: line {}: t_created {} is earlier than the previous row's {}",
                    ln + 1,
                    a.t_created,
                    prev.t_created
                )));
            }
        }
        out.push(a);
    }
    Ok(out)
}

/// Where created vehicles come from.
pub enum Source<'a> {
    /// Replay a list of arrivals.
    Replay(&'a [Arrival]),
    /// Draw them from a seeded stream, as the environments do.
    Random(Xoshiro256PlusPlus),
}

/// One trajectory sample (state after the step at time `t`).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    pub t: f64,
    /// Index of the vehicle in creation order (of a merging vehicle: in the
    /// list of replayed ones).
    pub id: u32,
    /// A replayed merging vehicle (its recorded state).
    pub ego: bool,
    pub d: f64,
    pub v: f64,
    pub a: f64,
    /// Desired speed [m/s] (NaN for a merging vehicle recorded without one).
    pub v0: f64,
    /// Leader's index and bumper-to-bumper gap, if any.
    pub leader: Option<(u32, f64)>,
}

/// What a simulation did besides its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulated {
    /// The insertion step of every inserted vehicle (index = creation order).
    pub inserted_at: Vec<u64>,
    /// Arrivals dropped because `traffic.max_queue` were already waiting.
    pub dropped: u32,
    /// Insertions that found `traffic.max_vehicles` on the road and waited.
    pub full: u32,
}

/// Simulate `seconds` of traffic on one road; call `sink` for every vehicle
/// on the road after every step, front first.
pub fn simulate(
    cfg: &Config,
    source: Source<'_>,
    seconds: f64,
    sink: impl FnMut(&Sample),
) -> Simulated {
    simulate_merging(cfg, source, &[], seconds, sink)
}

/// [`simulate`] among recorded merging vehicles (`ego_replay`): the main-road
/// vehicles react to each by the junction rules while it follows its
/// recorded states; after the main-road vehicles of a step, `sink` gets the
/// merging vehicles recorded at that step (`ego` set, ids in `egos` order).
pub fn simulate_merging(
    cfg: &Config,
    mut source: Source<'_>,
    egos: &[EgoTrack],
    seconds: f64,
    mut sink: impl FnMut(&Sample),
) -> Simulated {
    // The replay steps its lane outside the environment's step, which is
    // what compiles the AVX-512 pass inline: here the AVX2 pass, a function
    // compiled for its features, is the fast one (the same bits).
    let road = Road::new(cfg).outside_step();
    let dt = cfg.run.dt;
    let mut t = TrafficBlock::new(&road, 1);
    let steps = (seconds / dt).round() as u64;
    let mut next = 0usize;
    let mut inserted_at = Vec::new();
    let mut next_inserted = 0u32;
    let mut ms = Vec::new();
    for k in 0..steps {
        let created = match &mut source {
            Source::Replay(list) => {
                // At most one creation per step under SUMO's flow; extra rows of
                // the same step are created one step later each.
                let due = list
                    .get(next)
                    .filter(|a| (a.t_created / dt).round() as u64 <= k);
                due.map(|a| {
                    next += 1;
                    a.speed_factor
                })
            }
            Source::Random(rng) => road.arrivals.draw_creation(rng),
        };
        active(egos, k, road.junction.start, &mut ms);
        if t.step_env_merging(&road, 0, &ms, created) {
            inserted_at.push(k);
            next_inserted += 1;
        }
        let time = (k as f64 * dt * 1e9).round() / 1e9;
        let l = t.lane(0);
        for i in 0..l.d.len() {
            let leader = (i > 0).then(|| (l.id[i - 1], l.d[i - 1] - road.length - l.d[i]));
            sink(&Sample {
                t: time,
                id: l.id[i],
                ego: false,
                d: l.d[i],
                v: l.v[i],
                a: l.a[i],
                v0: l.v0[i],
                leader,
            });
        }
        for (e, tr) in egos.iter().enumerate() {
            if let Some(i) = tr.at(k) {
                // The recorded acceleration, else the one over the last step.
                let a = match (tr.a[i], i) {
                    (a, _) if !a.is_nan() => a,
                    (_, 0) => 0.0,
                    _ => (tr.v[i] - tr.v[i - 1]) / dt,
                };
                sink(&Sample {
                    t: time,
                    id: e as u32,
                    ego: true,
                    d: tr.d[i],
                    v: tr.v[i],
                    a,
                    v0: tr.v_des,
                    leader: None,
                });
            }
        }
    }
    debug_assert_eq!(next_inserted as usize, inserted_at.len());
    Simulated {
        inserted_at,
        dropped: t.queue.dropped[0],
        full: t.full[0],
    }
}

/// Write SUMO-style trajectory CSV rows (header included).
pub struct CsvSink<W: Write> {
    out: W,
    names: Vec<String>,
    /// Names of the replayed merging vehicles; `Some` adds the `ego` column.
    egos: Option<Vec<String>>,
    limit: f64,
    pub error: Option<std::io::Error>,
}

impl<W: Write> CsvSink<W> {
    /// `names[i]` names creation-order index i (missing ones are `main.i`).
    pub fn new(out: W, names: Vec<String>, limit: f64) -> std::io::Result<Self> {
        Self::with_egos(out, names, None, limit)
    }

    /// [`CsvSink::new`] with the names of replayed merging vehicles (in
    /// [`simulate_merging`]'s order), which adds the `ego` column.
    pub fn with_egos(
        mut out: W,
        names: Vec<String>,
        egos: Option<Vec<String>>,
        limit: f64,
    ) -> std::io::Result<Self> {
        let ego_col = if egos.is_some() { ",ego" } else { "" };
        writeln!(
            out,
            "t,id,d,v,a,speed_factor,v_des,leader,leader_gap{ego_col}"
        )?;
        Ok(Self {
            out,
            names,
            egos,
            limit,
            error: None,
        })
    }

    fn name(&self, id: u32) -> String {
        self.names
            .get(id as usize)
            .cloned()
            .unwrap_or_else(|| format!("main.{id}"))
    }

    fn ego_name(&self, id: u32) -> String {
        self.egos
            .as_ref()
            .and_then(|e| e.get(id as usize).cloned())
            .unwrap_or_else(|| format!("ego.{id}"))
    }

    /// Write one sample.
    pub fn write(&mut self, s: &Sample) {
        if self.error.is_some() {
            return;
        }
        let (leader, gap) = match s.leader {
            Some((l, g)) => (self.name(l), format!("{g}")),
            None => (String::new(), String::new()),
        };
        let (f, v0) = if s.v0.is_nan() {
            (String::new(), String::new())
        } else {
            let f = s.v0 / self.limit;
            (format!("{}", (f * 1e4).round() / 1e4), format!("{}", s.v0))
        };
        let (name, ego) = match (&self.egos, s.ego) {
            (None, _) => (self.name(s.id), ""),
            (Some(_), false) => (self.name(s.id), ",0"),
            (Some(_), true) => (self.ego_name(s.id), ",1"),
        };
        let r = writeln!(
            self.out,
            "{},{},{},{},{},{},{},{},{}{}",
            s.t, name, s.d, s.v, s.a, f, v0, leader, gap, ego
        );
        if let Err(e) = r {
            self.error = Some(e);
        }
    }

    /// Flush and surface the first write error.
    pub fn finish(mut self) -> std::io::Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_arrivals_name_line_and_column() {
        let e = parse_arrivals("id,t_created\nmain.0,0.1\n", "f.csv").unwrap_err();
        assert!(
            e.to_string().contains("speed_factor") && e.to_string().contains("f.csv"),
            "{e}"
        );
        let e = parse_arrivals(
            "id,t_created,speed_factor\nmain.0,0.1,1.0\nmain.1,x,1.0\n",
            "f.csv",
        )
        .unwrap_err();
        let m = e.to_string();
        assert!(
            m.contains("line 3") && m.contains("t_created") && m.contains("\"x\""),
            "{m}"
        );
        let e = parse_arrivals("id,t_created,speed_factor\nmain.0,0.1\n", "f.csv").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let bad = |rows: &str| {
            let text = format!("id,t_created,speed_factor\nmain.0,0.1,1.0\n{rows}");
            parse_arrivals(&text, "f.csv").unwrap_err().to_string()
        };
        let m = bad("main.1,0.2,1.0,7\n");
        assert!(m.contains("line 3") && m.contains("4 fields"), "{m}");
        let m = bad("main.0,0.2,1.0\n");
        assert!(m.contains("line 3") && m.contains("line 2"), "{m}");
        let m = bad("main.1,0.2,1e300\n");
        assert!(m.contains("line 3") && m.contains("speed_factor"), "{m}");
    }

    #[test]
    fn random_source_is_reproducible() {
        use crate::rng::SeedableRng;
        let cfg = Config::default();
        let run = |seed| {
            let mut rows = Vec::new();
            simulate(
                &cfg,
                Source::Random(Xoshiro256PlusPlus::seed_from_u64(seed)),
                60.0,
                |s| rows.push((s.id, s.d.to_bits())),
            );
            rows
        };
        assert_eq!(run(1), run(1));
        assert_ne!(run(1), run(2));
    }

    /// A flow the road cannot take is counted, not lost silently: arrivals
    /// beyond the queue are dropped, and a road at capacity holds insertions.
    #[test]
    fn dropped_arrivals_and_a_full_road_are_counted() {
        use crate::rng::SeedableRng;
        let run = |sets: &[&str]| {
            let s: Vec<String> = sets.iter().map(|x| x.to_string()).collect();
            let cfg = Config::load(None, &s).unwrap();
            let rng = Xoshiro256PlusPlus::seed_from_u64(3);
            simulate(&cfg, Source::Random(rng), 120.0, |_| {})
        };
        let calm = run(&[]);
        assert_eq!((calm.dropped, calm.full), (0, 0));
        let flood = run(&["traffic.arrival_rate=10", "traffic.max_queue=4"]);
        assert!(flood.dropped > 500, "{flood:?}");
        let small = run(&["traffic.max_vehicles=4"]);
        assert!(small.full > 0 && small.inserted_at.len() < calm.inserted_at.len());
    }
}
