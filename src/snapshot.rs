//! Lossless binary snapshots of dynamic state, for bit-identical resume
//! ([`VecEnv::save_state`](crate::vecenv::VecEnv::save_state), the replay
//! buffer, the trainer's `resume.bin`).
//!
//! A snapshot is a flat sequence of fields, each
//! `kind: u8 | name_len: u8 | name | count: u64 | count values`, all
//! little-endian; values are raw `u8`, `u32`, `u64`, `f32` or `f64` bits, so
//! every float round-trips exactly. The reader names the field it expects and
//! the count it needs, so a snapshot of another layout or shape is refused
//! with an [`Error::Input`] naming the field and both values, never a panic
//! (no allocation is sized from file contents: reads go into the caller's
//! columns or borrow from the input). Random streams are stored as their
//! four state words.

use crate::error::{Error, Result};
use crate::rng::Xoshiro256PlusPlus;
use std::io::Write;

/// Type of the values of a field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
enum Kind {
    U8 = 1,
    U32 = 2,
    U64 = 3,
    F32 = 4,
    F64 = 5,
}

/// Values that can be stored raw.
trait Raw: Copy {
    const KIND: Kind;
    const SIZE: usize;
    fn put(self, out: &mut Vec<u8>);
    fn get(b: &[u8]) -> Self;
}

macro_rules! raw {
    ($t:ty, $k:expr) => {
        impl Raw for $t {
            const KIND: Kind = $k;
            const SIZE: usize = std::mem::size_of::<$t>();
            #[inline]
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            #[inline]
            fn get(b: &[u8]) -> Self {
                <$t>::from_le_bytes(b.try_into().expect("field width"))
            }
        }
    };
}
raw!(u8, Kind::U8);
raw!(u32, Kind::U32);
raw!(u64, Kind::U64);
raw!(f32, Kind::F32);
raw!(f64, Kind::F64);

/// The four state words of a xoshiro stream (its serde form).
#[derive(serde::Serialize, serde::Deserialize)]
struct Words {
    s: [u64; 4],
}

fn rng_words(g: &Xoshiro256PlusPlus) -> [u64; 4] {
    let v = serde_json::to_value(g).expect("rng serialises");
    serde_json::from_value::<Words>(v)
        .expect("xoshiro state is four words")
        .s
}

fn rng_of(s: [u64; 4]) -> Xoshiro256PlusPlus {
    serde_json::from_value(serde_json::to_value(Words { s }).expect("words serialise"))
        .expect("four words are a xoshiro state")
}

/// Writes fields to any `Write` (a `Vec<u8>`, or a buffered file for the
/// replay buffer). The first I/O error is kept and returned by [`finish`](Self::finish).
pub struct Writer<W: Write> {
    w: W,
    buf: Vec<u8>,
    err: Option<std::io::Error>,
}

impl<W: Write> Writer<W> {
    pub fn new(w: W) -> Self {
        Self {
            w,
            buf: Vec::with_capacity(1 << 16),
            err: None,
        }
    }

    fn flush_buf(&mut self) {
        if self.err.is_none() {
            if let Err(e) = self.w.write_all(&self.buf) {
                self.err = Some(e);
            }
        }
        self.buf.clear();
    }

    fn field<T: Raw>(&mut self, name: &str, xs: &[T]) {
        assert!(name.len() <= u8::MAX as usize, "field name too long");
        self.buf.push(T::KIND as u8);
        self.buf.push(name.len() as u8);
        self.buf.extend_from_slice(name.as_bytes());
        (xs.len() as u64).put(&mut self.buf);
        for chunk in xs.chunks(8192) {
            for &x in chunk {
                x.put(&mut self.buf);
            }
            if self.buf.len() >= 1 << 16 {
                self.flush_buf();
            }
        }
    }

    pub fn u8s(&mut self, name: &str, xs: &[u8]) {
        self.field(name, xs)
    }
    pub fn u32s(&mut self, name: &str, xs: &[u32]) {
        self.field(name, xs)
    }
    pub fn u64s(&mut self, name: &str, xs: &[u64]) {
        self.field(name, xs)
    }
    pub fn f32s(&mut self, name: &str, xs: &[f32]) {
        self.field(name, xs)
    }
    pub fn f64s(&mut self, name: &str, xs: &[f64]) {
        self.field(name, xs)
    }
    /// One `u64`.
    pub fn u64(&mut self, name: &str, x: u64) {
        self.field(name, &[x])
    }
    /// A text value (format tags, approach names).
    pub fn str(&mut self, name: &str, s: &str) {
        self.field(name, s.as_bytes())
    }
    /// Random streams, four words each.
    pub fn rngs(&mut self, name: &str, gs: &[Xoshiro256PlusPlus]) {
        let w: Vec<u64> = gs.iter().flat_map(rng_words).collect();
        self.field(name, &w)
    }

    /// Flush and return the sink, or the first I/O error.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.flush_buf();
        if let Some(e) = self.err {
            return Err(e);
        }
        self.w.flush()?;
        Ok(self.w)
    }
}

impl Writer<Vec<u8>> {
    /// A writer into memory.
    pub fn bytes() -> Self {
        Self::new(Vec::new())
    }
    /// The bytes written (writing to memory cannot fail).
    pub fn into_bytes(self) -> Vec<u8> {
        self.finish().expect("writing to memory")
    }
}

/// Reads the fields of a snapshot in order, checking kinds, names and counts.
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    origin: String,
}

impl<'a> Reader<'a> {
    /// A reader over `bytes`; `origin` (a file, "env state") prefixes errors.
    pub fn new(bytes: &'a [u8], origin: impl Into<String>) -> Self {
        Self {
            bytes,
            pos: 0,
            origin: origin.into(),
        }
    }

    /// An [`Error::Input`] prefixed with the origin.
    pub fn error(&self, msg: impl std::fmt::Display) -> Error {
        Error::Input(format!("{}: {msg}", self.origin))
    }

    fn take(&mut self, n: usize, name: &str) -> Result<&'a [u8]> {
        if self.bytes.len() - self.pos < n {
            return Err(self.error(format!("truncated in field `{name}`")));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// The header of the next field, which must be `name` of kind `T`;
    /// returns its count.
    fn header<T: Raw>(&mut self, name: &str) -> Result<usize> {
        let h = self.take(2, name)?;
        let (kind, len) = (h[0], h[1] as usize);
        let got = self.take(len, name)?;
        if got != name.as_bytes() || kind != T::KIND as u8 {
            return Err(self.error(format!(
                "expected field `{name}` ({:?}), found `{}` (kind {kind}): not a snapshot of this layout",
                T::KIND,
                String::from_utf8_lossy(got)
            )));
        }
        let count = u64::get(self.take(8, name)?);
        usize::try_from(count).map_err(|_| self.error(format!("field `{name}`: count {count}")))
    }

    /// The raw values of field `name`, which must hold exactly `want` values.
    fn values<T: Raw>(&mut self, name: &str, want: usize) -> Result<&'a [u8]> {
        let count = self.header::<T>(name)?;
        if count != want {
            return Err(self.error(format!(
                "field `{name}` holds {count} values, expected {want}"
            )));
        }
        self.take(count * T::SIZE, name)
    }

    fn read_slice<T: Raw>(&mut self, name: &str, out: &mut [T]) -> Result<()> {
        let raw = self.values::<T>(name, out.len())?;
        for (o, c) in out.iter_mut().zip(raw.chunks_exact(T::SIZE)) {
            *o = T::get(c);
        }
        Ok(())
    }

    pub fn u8s_into(&mut self, name: &str, out: &mut [u8]) -> Result<()> {
        self.read_slice(name, out)
    }
    pub fn u32s_into(&mut self, name: &str, out: &mut [u32]) -> Result<()> {
        self.read_slice(name, out)
    }
    pub fn u64s_into(&mut self, name: &str, out: &mut [u64]) -> Result<()> {
        self.read_slice(name, out)
    }
    pub fn f32s_into(&mut self, name: &str, out: &mut [f32]) -> Result<()> {
        self.read_slice(name, out)
    }
    pub fn f64s_into(&mut self, name: &str, out: &mut [f64]) -> Result<()> {
        self.read_slice(name, out)
    }

    /// One `u64`.
    pub fn u64(&mut self, name: &str) -> Result<u64> {
        let mut x = [0u64];
        self.u64s_into(name, &mut x)?;
        Ok(x[0])
    }

    /// A `u8` field of any length, borrowed (a nested snapshot).
    pub fn u8s(&mut self, name: &str) -> Result<&'a [u8]> {
        let count = self.header::<u8>(name)?;
        self.take(count, name)
    }

    /// `u64` words of any length up to `max`, e.g. a list of records.
    pub fn u64s(&mut self, name: &str, max: usize) -> Result<Vec<u64>> {
        let count = self.header::<u64>(name)?;
        if count > max {
            return Err(self.error(format!(
                "field `{name}` holds {count} values, at most {max} allowed"
            )));
        }
        let raw = self.take(count * 8, name)?;
        Ok(raw.chunks_exact(8).map(u64::get).collect())
    }

    /// Check that the stored `u64` `name` (a shape: envs, widths, capacity)
    /// equals this side's `have`; `what` names it in the error.
    pub fn expect(&mut self, name: &str, have: u64, what: &str) -> Result<()> {
        let saved = self.u64(name)?;
        if saved != have {
            return Err(self.error(format!(
                "saved with {what} = {saved}, but this one has {what} = {have}"
            )));
        }
        Ok(())
    }

    /// Check a stored text value (format tag, approach).
    pub fn expect_str(&mut self, name: &str, have: &str) -> Result<()> {
        let saved = self.u8s(name)?;
        if saved != have.as_bytes() {
            return Err(self.error(format!(
                "`{name}` is {:?}, expected {have:?}",
                String::from_utf8_lossy(saved)
            )));
        }
        Ok(())
    }

    /// Random streams into `out` (four words each).
    pub fn rngs_into(&mut self, name: &str, out: &mut [Xoshiro256PlusPlus]) -> Result<()> {
        let raw = self.values::<u64>(name, out.len() * 4)?;
        for (g, c) in out.iter_mut().zip(raw.chunks_exact(32)) {
            let s: [u64; 4] = std::array::from_fn(|k| u64::get(&c[8 * k..8 * k + 8]));
            if s == [0; 4] {
                return Err(self.error(format!("field `{name}`: all-zero random state")));
            }
            *g = rng_of(s);
        }
        Ok(())
    }

    /// Check that every byte was read.
    pub fn finish(self) -> Result<()> {
        if self.pos != self.bytes.len() {
            return Err(self.error(format!(
                "{} unexpected bytes after the last field",
                self.bytes.len() - self.pos
            )));
        }
        Ok(())
    }
}

/// A bool stored as a word; anything but 0 or 1 is corrupt.
pub fn bool_of(w: u64) -> Option<bool> {
    match w {
        0 => Some(false),
        1 => Some(true),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{Rng, SeedableRng};

    #[test]
    fn round_trips_exactly_and_checks_fields() {
        let mut g = Xoshiro256PlusPlus::seed_from_u64(5);
        g.next_u64();
        let xs = [0.1f64, -0.0, f64::MIN_POSITIVE / 3.0, f64::NAN, 1e308];
        let mut w = Writer::bytes();
        w.str("format", "test-1");
        w.u64("n", 3);
        w.f64s("xs", &xs);
        w.f32s("ys", &[1.5f32, f32::INFINITY]);
        w.rngs("rng", std::slice::from_ref(&g));
        let bytes = w.into_bytes();

        let mut r = Reader::new(&bytes, "mem");
        r.expect_str("format", "test-1").unwrap();
        r.expect("n", 3, "envs").unwrap();
        let mut back = [0f64; 5];
        r.f64s_into("xs", &mut back).unwrap();
        assert!(xs
            .iter()
            .zip(&back)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        let mut ys = [0f32; 2];
        r.f32s_into("ys", &mut ys).unwrap();
        assert_eq!(ys, [1.5, f32::INFINITY]);
        let mut h = [Xoshiro256PlusPlus::seed_from_u64(0)];
        r.rngs_into("rng", &mut h).unwrap();
        assert_eq!(h[0].next_u64(), g.next_u64());
        r.finish().unwrap();

        // Shape, name and length mismatches are errors, not panics.
        let mut r = Reader::new(&bytes, "mem");
        r.expect_str("format", "test-1").unwrap();
        let e = r.expect("n", 4, "envs").unwrap_err().to_string();
        assert!(
            e.contains("mem") && e.contains("= 3") && e.contains("= 4"),
            "{e}"
        );
        let mut r = Reader::new(&bytes, "mem");
        let e = r.expect("n", 3, "envs").unwrap_err().to_string();
        assert!(e.contains("expected field `n`"), "{e}");
        let mut r = Reader::new(&bytes[..bytes.len() - 3], "mem");
        r.expect_str("format", "test-1").unwrap();
        r.expect("n", 3, "envs").unwrap();
        r.f64s_into("xs", &mut back).unwrap();
        let e = r.f32s_into("ys", &mut [0f32; 3]).unwrap_err().to_string();
        assert!(e.contains("holds 2 values, expected 3"), "{e}");
        let mut r = Reader::new(&bytes[..bytes.len() - 3], "mem");
        r.expect_str("format", "test-1").unwrap();
        r.expect("n", 3, "envs").unwrap();
        r.f64s_into("xs", &mut back).unwrap();
        r.f32s_into("ys", &mut ys).unwrap();
        let e = r.rngs_into("rng", &mut h).unwrap_err().to_string();
        assert!(e.contains("truncated in field `rng`"), "{e}");
        assert!(Reader::new(&bytes, "mem").finish().is_err());
    }
}
