//! Stable run ids: `<approach>[_<key>=<value>…]_seed<seed>-<8 hex>`, the hex
//! being 64-bit FNV-1a (folded to 32 bits) of the run's canonical settings.
//!
//! FNV-1a is implemented here (not `DefaultHasher`, whose output may change
//! between Rust releases) so that an id computed today finds the same run
//! folder on any machine and with any later batchsim: a sweep's completed
//! runs are recognised by their folder name alone.

use super::plan::EvalPlan;
use crate::Approach;

/// 64-bit FNV-1a of `bytes`: a fixed, documented hash (unlike `DefaultHasher`,
/// stable across Rust versions and platforms), used for run ids.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The canonical settings of a run: sorted `key=value` lines of its overrides
/// and evaluation budget. Its FNV-1a is the hex suffix of the run id.
pub fn canonical(overrides: &[String], eval: &EvalPlan) -> String {
    let mut lines: Vec<String> = overrides.to_vec();
    lines.push(format!("eval.steps={}", eval.steps));
    lines.push(format!(
        "eval.episodes={}",
        eval.episodes.map_or("none".into(), |e| e.to_string())
    ));
    lines.push(format!(
        "eval.envs={}",
        eval.envs.map_or("none".into(), |e| e.to_string())
    ));
    lines.push(format!("eval.seed_offset={}", eval.seed_offset));
    lines.sort();
    lines.iter().map(|l| format!("{l}\n")).collect()
}

pub fn run_id(
    approach: Approach,
    combo: &[(String, String)],
    seed: u64,
    overrides: &[String],
    eval: &EvalPlan,
) -> String {
    let h = fnv1a64(canonical(overrides, eval).as_bytes());
    let mut id = approach.name().to_string();
    for (k, v) in combo {
        let short = k.rsplit('.').next().unwrap_or(k);
        id.push('_');
        id.push_str(&sanitize(&format!("{short}={}", v.trim_matches('"'))));
    }
    format!("{id}_seed{seed}-{:08x}", (h ^ (h >> 32)) as u32)
}

/// Keep a label file-name safe: letters, digits and `.=+-` stay, others become `_`.
fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || ".=+-".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a64_reference_values() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn labels_are_file_name_safe() {
        assert_eq!(sanitize("name=a b/c"), "name=a_b_c");
        let e = EvalPlan::default();
        let combo = [("reward.w_c".to_string(), "0.005".to_string())];
        let id = run_id(Approach::SeqAccel, &combo, 4, &["x.y=1".into()], &e);
        assert!(
            id.starts_with("seq-accel_w_c=0.005_seed4-") && id.len() == 34,
            "{id}"
        );
    }
}
