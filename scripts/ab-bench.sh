#!/usr/bin/env bash
# `bench env` of two builds, alternating in one run (docs/BENCHMARKS.md, "how
# measured"): this machine's speed drifts by up to 2x within minutes, so a
# figure means something only as a ratio to a baseline measured beside it.
#
#   scripts/ab-bench.sh [options] BASE [NEW]      two git revisions (NEW: HEAD)
#   scripts/ab-bench.sh [options] --bins A B      two batchsim binaries
#
# Options: --rounds N (6), --seconds S per run (3), --envs N (4096),
# --threads N (0 = all cores), --policy P (constant:0).
#
# A revision is built once (release, its own target folder) under
# ${AB_DIR:-/tmp/batchsim-ab}/<commit>/ and reused by later calls. Each round
# runs both builds, the first one first in odd rounds and second in even
# ones; it prints each round's env-steps/s and NEW/BASE, then the median,
# smallest and largest ratio, with the date, the CPU and the core-speed probe
# (a contended or throttled host reads low). Bad arguments exit with 2.
set -euo pipefail
cd "$(dirname "$0")/.."

usage() {
    sed -n '/^#   scripts/,/^# --threads/p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
}
bad() {
    echo "ab-bench: $*" >&2
    exit 2
}
posint() { [[ $2 =~ ^[1-9][0-9]*$ ]] || bad "$1 must be a whole number > 0, got '$2'"; }

rounds=6 seconds=3 envs=4096 threads=0 policy=constant:0 bins=()
revs=()
while (($#)); do
    case $1 in
    --rounds | --seconds | --envs | --threads | --policy)
        (($# >= 2)) || bad "$1 needs a value"
        case $1 in
        --rounds) posint "$1" "$2" && rounds=$2 ;;
        --seconds) [[ $2 =~ ^[0-9]+([.][0-9]+)?$ ]] && awk -v s="$2" 'BEGIN { exit !(s > 0) }' ||
            bad "--seconds must be a number > 0, got '$2'"
            seconds=$2 ;;
        --envs) posint "$1" "$2" && envs=$2 ;;
        --threads) [[ $2 =~ ^[0-9]+$ ]] || bad "--threads must be a whole number >= 0, got '$2'"
            threads=$2 ;;
        --policy) policy=$2 ;;
        esac
        shift 2 ;;
    --bins)
        (($# >= 3)) || bad "--bins needs two binaries"
        bins=("$2" "$3")
        shift 3 ;;
    -h | --help) usage ;;
    -*) bad "unknown option '$1' (see --help)" ;;
    *) revs+=("$1"); shift ;;
    esac
done

commit_of() { git rev-parse --verify --quiet "$1^{commit}" || bad "'$1' is not a git revision here"; }

# The release binary of commit $1, built once; its path in $built.
build() {
    local dir=${AB_DIR:-/tmp/batchsim-ab}/$1
    if [[ ! -x $dir/batchsim ]]; then
        echo "ab-bench: building $1 in $dir (a release build, minutes)" >&2
        mkdir -p "$dir"
        rm -rf "$dir/src"
        git worktree prune
        git worktree add --quiet --detach "$dir/src" "$1"
        CARGO_TARGET_DIR=$dir/target cargo build --release \
            --manifest-path "$dir/src/Cargo.toml" --bin batchsim
        cp "$dir/target/release/batchsim" "$dir/batchsim"
        git worktree remove --force "$dir/src"
    fi
    built=$dir/batchsim
}

if ((${#bins[@]})); then
    ((${#revs[@]} == 0)) || bad "give either two revisions or --bins, not both"
    for b in "${bins[@]}"; do [[ -x $b ]] || bad "'$b' is not an executable file"; done
    base=${bins[0]} new=${bins[1]} base_name=${bins[0]} new_name=${bins[1]}
else
    ((${#revs[@]} >= 1 && ${#revs[@]} <= 2)) || usage
    ((${#revs[@]} == 2)) || revs+=(HEAD)
    base_commit=$(commit_of "${revs[0]}")
    new_commit=$(commit_of "${revs[1]}")
    build "$base_commit"
    base=$built
    build "$new_commit"
    new=$built
    base_name=${base_commit:0:7} new_name=${new_commit:0:7}
fi

# One `bench env --json` run: "steps_per_s probe_ghz".
run() {
    local out
    out=$("$1" bench env --envs "$envs" --seconds "$seconds" --threads "$threads" \
        --policy "$policy" --json) || bad "'$1 bench env' failed"
    awk '/"env_steps_per_s_excluding_fill"/ { gsub(/[,]/, ""); s = $2 }
         /"before"/ { gsub(/[,]/, ""); g = $2 }
         END { if (s == "") exit 1; printf "%.0f %.2f\n", s, g }' <<<"$out" ||
        bad "no env_steps_per_s_excluding_fill in the output of '$1'"
}

cpu=$(awk -F': ' '/^model name/ { print $2; exit }' /proc/cpuinfo 2>/dev/null || true)
echo "bench env: $envs envs, $seconds s, threads $threads, policy $policy; $(date -u '+%Y-%m-%d %H:%M UTC'); ${cpu:-unknown CPU}, $(nproc) cores"
echo "base $base_name, new $new_name"
printf '%5s  %14s  %14s  %7s  %s\n' round "base M/s" "new M/s" new/base "probe GHz (base, new)"
ratios=()
for ((r = 1; r <= rounds; r++)); do
    if ((r % 2)); then
        rb=$(run "$base")
        rn=$(run "$new")
    else
        rn=$(run "$new")
        rb=$(run "$base")
    fi
    read -r b gb <<<"$rb"
    read -r n gn <<<"$rn"
    read -r b_m n_m ratio < <(awk -v n="$n" -v b="$b" 'BEGIN { printf "%.2f %.2f %.3f\n", b / 1e6, n / 1e6, n / b }')
    ratios+=("$ratio")
    printf '%5d  %14s  %14s  %7s  %s, %s\n' "$r" "$b_m" "$n_m" "$ratio" "$gb" "$gn"
done
printf '%s\n' "${ratios[@]}" | sort -g | awk '{ x[NR] = $1 }
    END { m = (NR % 2) ? x[(NR + 1) / 2] : (x[NR / 2] + x[NR / 2 + 1]) / 2
          printf "new/base: median %.3f, range %.3f-%.3f over %d rounds\n", m, x[1], x[NR], NR }'
