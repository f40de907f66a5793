//! Checksums of the files a run resumes from: `resume.bin` carries one of
//! its whole content in its header (`sac::resume`), every checkpoint one of
//! its tensors and metadata in its metadata (`sac::checkpoint`), so that a
//! file damaged after it was written (a flipped bit on disk, a torn copy) is
//! refused instead of silently restored.
//!
//! The algorithm is XXH3 with 64-bit output (the `xxhash-rust` crate): made
//! for detecting accidental corruption, not tampering; a random change
//! passes with probability 2⁻⁶⁴; it streams, so the 100 MB resume state is
//! hashed as it is written; and at ≈ 10 GB/s it costs a few milliseconds of
//! a save that `fsync` dominates.

use std::io::Write;
use xxhash_rust::xxh3::Xxh3;

/// The algorithm's name, as stored beside the value.
pub const ALGORITHM: &str = "xxh3-64";

/// XXH3-64 of `bytes`.
pub fn xxh3(bytes: &[u8]) -> u64 {
    xxhash_rust::xxh3::xxh3_64(bytes)
}

/// A streaming XXH3-64.
#[derive(Clone, Default)]
pub struct Hasher(Xxh3);

impl Hasher {
    pub fn new() -> Self {
        Self(Xxh3::new())
    }
    pub fn update(&mut self, bytes: &[u8]) {
        self.0.update(bytes)
    }
    pub fn digest(&self) -> u64 {
        self.0.digest()
    }
}

/// A writer that hashes every byte it passes on to `inner`.
pub struct Hashing<W> {
    inner: W,
    hasher: Hasher,
}

impl<W: Write> Hashing<W> {
    pub fn new(inner: W) -> Self {
        Self {
            inner,
            hasher: Hasher::new(),
        }
    }
    /// The hash of everything written so far.
    pub fn digest(&self) -> u64 {
        self.hasher.digest()
    }
}

impl<W: Write> Write for Hashing<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// `x` as 16 lower-case hex digits (how checksums appear in metadata and messages).
pub fn hex(x: u64) -> String {
    format!("{x:016x}")
}

/// `hex`'s inverse; `None` unless exactly 16 hex digits.
pub fn parse_hex(s: &str) -> Option<u64> {
    (s.len() == 16)
        .then(|| u64::from_str_radix(s, 16).ok())
        .flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streaming_equals_one_shot_and_known_values() {
        // The reference implementation's value for empty input (seed 0).
        assert_eq!(xxh3(b""), 0x2d06_8005_38d3_94c2);
        let data: Vec<u8> = (0..100_000u32).map(|i| (i * 7 + i / 13) as u8).collect();
        let mut w = Hashing::new(Vec::new());
        for chunk in data.chunks(777) {
            w.write_all(chunk).unwrap();
        }
        assert_eq!(w.digest(), xxh3(&data));
        assert_eq!(w.inner, data);
        let mut flipped = data.clone();
        flipped[50_000] ^= 1;
        assert_ne!(xxh3(&flipped), xxh3(&data));
        assert_eq!(parse_hex(&hex(xxh3(&data))), Some(xxh3(&data)));
        assert_eq!(parse_hex("12"), None);
        assert_eq!(parse_hex("zzzzzzzzzzzzzzzz"), None);
    }
}
