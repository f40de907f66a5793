//! Memory: large zeroed f32 columns backed by transparent huge pages where
//! the kernel offers them (Linux `madvise(MADV_HUGEPAGE)`; a hint, never an
//! error), and the check that a command's allocations fit before it makes
//! them ([`ensure_fits`]).
//!
//! The replay buffer (docs/MODEL.md §7: 1 000 000 transitions, ≈ 104 MB) is read at
//! 256 random rows per update. With 4 KiB pages nearly every row costs a
//! TLB miss and a page walk on top of its cache misses; with 2 MiB pages
//! the whole buffer fits the second-level TLB. Contents and results are
//! unchanged: only the page size differs.

/// Columns at least this large (bytes) ask for huge pages.
const HUGE_MIN_BYTES: usize = 4 << 20;
/// The huge page size on x86-64 Linux.
#[cfg(target_os = "linux")]
const HUGE_PAGE: usize = 2 << 20;

/// `n` zeros, in memory the kernel is asked to back with huge pages when it
/// is large enough. The pages are not touched here (the allocation is
/// zero-filled lazily), so the first write faults them in as huge pages.
pub fn zeroed_f32(n: usize) -> Vec<f32> {
    let v = vec![0.0f32; n];
    if n * 4 >= HUGE_MIN_BYTES {
        advise_huge(v.as_ptr() as usize, n * 4);
    }
    v
}

#[cfg(target_os = "linux")]
fn advise_huge(addr: usize, len: usize) {
    // Only whole huge pages inside the allocation.
    let start = addr.next_multiple_of(HUGE_PAGE);
    let end = (addr + len) / HUGE_PAGE * HUGE_PAGE;
    if end > start {
        // SAFETY: [start, end) lies inside a live allocation of ours;
        // MADV_HUGEPAGE changes only how it is backed, not its contents.
        unsafe {
            libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_HUGEPAGE);
        }
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_huge(_addr: usize, _len: usize) {}

/// One part of a command's memory estimate: what needs it, naming the
/// option that sets its size (`"4096 environments (--envs)"`), and how many
/// bytes (from the allocations' own sizes: `BatchEnv::bytes_for`,
/// `Replay::bytes_for`, ...).
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    pub what: String,
    pub bytes: u64,
}

impl Item {
    pub fn new(what: impl Into<String>, bytes: u64) -> Self {
        Self {
            what: what.into(),
            bytes,
        }
    }
}

/// Memory the process may still take, and where the figure comes from.
#[derive(Debug, Clone, PartialEq)]
pub struct Available {
    pub bytes: u64,
    pub source: String,
}

/// `bytes` for people: `7.3 GB`, `512.0 kB` (powers of 1000).
pub fn human(bytes: u64) -> String {
    let units = ["B", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut x = bytes as f64;
    let mut u = 0;
    while x >= 1000.0 && u + 1 < units.len() {
        x /= 1000.0;
        u += 1;
    }
    match u {
        0 => format!("{bytes} B"),
        _ => format!("{x:.1} {}", units[u]),
    }
}

/// Refuse (an error naming every part, the total and the available figure)
/// when `items` need more memory than the machine has available: Linux's
/// `MemAvailable` and, inside a cgroup v2 with a memory limit (a container,
/// a Slurm job with cgroup enforcement), the limit's headroom. Elsewhere, or
/// with `BATCHSIM_NO_MEM_CHECK=1`, nothing is checked. Call it before the
/// allocations it estimates.
pub fn ensure_fits(items: &[Item]) -> crate::Result<()> {
    if std::env::var_os("BATCHSIM_NO_MEM_CHECK").is_some_and(|v| v == "1") {
        return Ok(());
    }
    match available() {
        Some(a) => check(items, &a),
        None => Ok(()),
    }
}

/// [`ensure_fits`] against a given figure.
pub fn check(items: &[Item], avail: &Available) -> crate::Result<()> {
    let need = items.iter().fold(0u64, |s, i| s.saturating_add(i.bytes));
    if need <= avail.bytes {
        return Ok(());
    }
    let parts: Vec<String> = items
        .iter()
        .filter(|i| i.bytes > 0)
        .map(|i| format!("{} ≈ {}", i.what, human(i.bytes)))
        .collect();
    Err(crate::Error::Input(format!(
        "not enough memory: this needs ≈ {} ({}), but ≈ {} is available ({}); \
         lower the sizes named (set BATCHSIM_NO_MEM_CHECK=1 to skip this check)",
        human(need),
        parts.join(", "),
        human(avail.bytes),
        avail.source
    )))
}

/// What the process may still allocate: see [`ensure_fits`].
pub fn available() -> Option<Available> {
    #[cfg(target_os = "linux")]
    {
        let text = std::fs::read_to_string("/proc/meminfo").ok()?;
        let mut a = Available {
            bytes: mem_available(&text)?,
            source: "MemAvailable in /proc/meminfo".into(),
        };
        if let Some((bytes, dir)) = cgroup_headroom(std::path::Path::new("/sys/fs/cgroup")) {
            if bytes < a.bytes {
                a = Available {
                    bytes,
                    source: format!("the memory limit of cgroup {dir} less its usage"),
                };
            }
        }
        Some(a)
    }
    #[cfg(not(target_os = "linux"))]
    None
}

/// `MemAvailable` of a `/proc/meminfo` text, in bytes.
fn mem_available(meminfo: &str) -> Option<u64> {
    let line = meminfo.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

/// The least headroom (`memory.max − memory.current`) of this process's
/// cgroup v2 and its ancestors under `root`, with the cgroup that sets it;
/// `None` without a cgroup v2 or a limit.
#[cfg(target_os = "linux")]
fn cgroup_headroom(root: &std::path::Path) -> Option<(u64, String)> {
    let own = std::fs::read_to_string("/proc/self/cgroup").ok()?;
    let rel = own.lines().find_map(|l| l.strip_prefix("0::"))?.trim();
    let mut dir = root.join(rel.trim_start_matches('/'));
    let mut best: Option<(u64, String)> = None;
    loop {
        let read = |f: &str| std::fs::read_to_string(dir.join(f)).ok();
        if let (Some(max), Some(cur)) = (read("memory.max"), read("memory.current")) {
            if let (Ok(max), Ok(cur)) = (max.trim().parse::<u64>(), cur.trim().parse::<u64>()) {
                let room = max.saturating_sub(cur);
                if best.as_ref().is_none_or(|(b, _)| room < *b) {
                    best = Some((room, dir.display().to_string()));
                }
            }
        }
        if dir == root || !dir.pop() || !dir.starts_with(root) {
            return best;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_check_names_every_part_and_both_figures() {
        let items = [
            Item::new("100000000 environments (--envs)", 730_000_000_000),
            Item::new("1000000 replay rows (sac.buffer_size)", 112_000_000),
        ];
        let avail = Available {
            bytes: 22_400_000_000,
            source: "MemAvailable in /proc/meminfo".into(),
        };
        let e = check(&items, &avail).unwrap_err().to_string();
        for want in [
            "730.1 GB",
            "--envs",
            "sac.buffer_size",
            "112.0 MB",
            "22.4 GB",
            "MemAvailable",
        ] {
            assert!(e.contains(want), "{want}: {e}");
        }
        assert!(check(&items[1..], &avail).is_ok());
        // Sizes that overflow a u64 saturate instead of wrapping to small ones.
        let huge = [Item::new("a", u64::MAX), Item::new("b", u64::MAX)];
        assert!(check(&huge, &avail).is_err());
        assert_eq!(human(999), "999 B");
        assert_eq!(human(1_500_000), "1.5 MB");
    }

    #[test]
    fn meminfo_is_read_in_bytes() {
        let text = "MemTotal:       24680000 kB\nMemFree:  100 kB\nMemAvailable:   22942796 kB\n";
        assert_eq!(mem_available(text), Some(22_942_796 * 1024));
        assert_eq!(mem_available("MemTotal: 5 kB\n"), None);
        #[cfg(target_os = "linux")]
        assert!(available().is_some_and(|a| a.bytes > 0));
    }

    #[test]
    fn huge_columns_are_zeroed_and_writable() {
        for n in [0, 1, 1000, (HUGE_MIN_BYTES / 4) + 3, 3 << 20] {
            let mut v = zeroed_f32(n);
            assert_eq!(v.len(), n);
            assert!(v.iter().all(|&x| x == 0.0));
            for (i, x) in v.iter_mut().enumerate().step_by(4099) {
                *x = i as f32;
            }
            assert!(v
                .iter()
                .enumerate()
                .step_by(4099)
                .all(|(i, &x)| x == i as f32));
        }
    }
}
