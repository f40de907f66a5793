#!/usr/bin/env bash
# configs/cluster/slurm-sweep.sh on a real Slurm scheduler (docs/SWEEPS.md):
# a single-node cluster on this machine (Debian's slurm-wlm 22.05 and munge;
# slurmctld and slurmd on 127.0.0.1, state under $WORK), then
#   1. an array job of 3 tasks over configs/sweeps/smoke.toml, whose
#      `batchsim report --json` must equal one process's running the same
#      plan (all but the wall-time metric) and whose eval.json files must be
#      byte-identical to that process's;
#   2. an array of 2 tasks over a longer plan (4 runs, 2 per task), one task
#      cancelled (scancel) in the middle of its second run and resubmitted
#      (sbatch --array=K ... --shard K/N), and another requeued (scontrol requeue) in the
#      middle of its second run: the runs that had finished are skipped (their
#      markers and eval.json untouched), and the report again equals one
#      process's.
# Installs what it needs with apt-get (skips with a loud message, exit 0, only
# where there is no apt-get or no root); needs the batchsim binary (BATCHSIM,
# else target/release/batchsim, else target/debug/batchsim, else it builds
# the release one). Stops the daemons it started on exit. Run as root:
#   bash scripts/slurm-local.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
# Everything of this run (daemons' state, logs, munge socket, sweep output)
# lives under WORK, and the daemons listen on free ports: two runs on one
# machine (CI of two branches) do not meet.
WORK=${SLURM_LOCAL_DIR:-/tmp/batchsim-slurm-local.$$}
T0=$(date +%s)
say() { echo "[slurm-local +$(($(date +%s) - T0)) s] $*"; }
die() { say "FAILED: $*"; exit 1; }
skip() {
    echo "################################################################"
    echo "# scripts/slurm-local.sh SKIPPED: $*"
    echo "################################################################"
    exit 0
}

[ "$(id -u)" = 0 ] || skip "needs root (munged, slurmd)"
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null ||
    ! command -v munged >/dev/null; then
    command -v apt-get >/dev/null || skip "no apt-get to install slurm-wlm and munge"
    say "installing slurm-wlm and munge (apt-get)"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        slurm-wlm munge >"$WORK.apt.log" 2>&1 || { cat "$WORK.apt.log"; die "apt-get install"; }
fi
say "$(slurmctld -V), $(munged -V 2>&1 | head -1)"

if [ -z "${BATCHSIM:-}" ]; then
    for b in target/release/batchsim target/debug/batchsim; do
        [ -x "$b" ] && BATCHSIM=$ROOT/$b && break
    done
fi
if [ -z "${BATCHSIM:-}" ]; then
    say "building the release binary"
    cargo build --release --quiet
    BATCHSIM=$ROOT/target/release/batchsim
fi
BATCHSIM=$(realpath "$BATCHSIM")
say "batchsim: $BATCHSIM"

# ---- the cluster -----------------------------------------------------------
HOST=$(hostname -s)
CPUS=$(nproc)
for pidfile in "$WORK"/run/*.pid; do # daemons of an earlier run of this WORK
    [ -f "$pidfile" ] && kill "$(cat "$pidfile")" 2>/dev/null && sleep 1
done
rm -rf "$WORK"
mkdir -p "$WORK"/{state,spool,log,run,out,munge}
chmod 755 "$WORK"
read -r CTLD_PORT SLURMD_PORT < <(python3 -c '
import socket
ss = [socket.socket() for _ in range(2)]
for s in ss:
    s.bind(("127.0.0.1", 0))
print(*[s.getsockname()[1] for s in ss])')
MUNGE_SOCKET=$WORK/munge/munge.socket
export SLURM_CONF=$WORK/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=batchsim-local
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
KillWait=5
MinJobAge=3600
# This run's munged; cred_expire: how long a requeued job waits before it
# starts again (default 120 s).
AuthInfo=socket=$MUNGE_SOCKET,cred_expire=10
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/run/slurmctld.pid
SlurmdPidFile=$WORK/run/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=6000 State=UNKNOWN
PartitionName=local Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF

STARTED=()
stop() {
    for pidfile in "${STARTED[@]}"; do
        [ -f "$pidfile" ] && kill "$(cat "$pidfile")" 2>/dev/null || true
    done
}
trap stop EXIT

[ -s /etc/munge/munge.key ] || mungekey --create
chown munge:munge /etc/munge/munge.key "$WORK/munge"
chmod 400 /etc/munge/munge.key
runuser -u munge -- /usr/sbin/munged --socket="$MUNGE_SOCKET" \
    --pid-file="$WORK/munge/munged.pid" --log-file="$WORK/munge/munged.log" \
    --seed-file="$WORK/munge/munged.seed"
STARTED+=("$WORK/munge/munged.pid")
munge -n --socket="$MUNGE_SOCKET" | unmunge --socket="$MUNGE_SOCKET" >/dev/null ||
    die "munge does not work"
slurmctld -f "$SLURM_CONF"
STARTED+=("$WORK/run/slurmctld.pid")
slurmd -f "$SLURM_CONF"
STARTED+=("$WORK/run/slurmd.pid")
for _ in $(seq 60); do
    state=$(sinfo -h -o %T 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 1
done
[ "$state" = idle ] || { tail -20 "$WORK"/log/*.log; die "the node is not idle: '$state'"; }
say "cluster up: $(sinfo -h -o '%P %D %c %m %T'), ports $CTLD_PORT/$SLURMD_PORT, in $WORK"

# ---- helpers ---------------------------------------------------------------
# Submit slurm-sweep.sh as an array; prints the job id.
submit() { # ARRAY PLAN OUT [batchsim sweep options]
    sbatch --parsable --array="$1" --cpus-per-task=1 --mem=1G \
        --chdir="$ROOT" --output="$WORK/log/%x-%A_%a.out" \
        --export=ALL,BATCHSIM="$BATCHSIM" \
        configs/cluster/slurm-sweep.sh "${@:2}"
}
wait_job() { # JOBID
    for _ in $(seq 600); do
        [ -z "$(squeue -h -j "$1" -o %i 2>/dev/null)" ] && return 0
        sleep 1
    done
    die "job $1 still queued after 10 min"
}
# Every task of job $1 completed with exit code 0 (one line per task).
check_job() {
    local lines bad
    lines=$(scontrol -o show job "$1")
    [ -n "$lines" ] || die "job $1 unknown"
    bad=$(echo "$lines" | grep -v 'JobState=COMPLETED .*ExitCode=0:0' || true)
    [ -z "$bad" ] || die "job $1: $(echo "$bad" | grep -o 'JobId=[0-9]* .*JobState=[A-Z_]*\|ExitCode=[0-9:]*' | tr '\n' ' ')"
}
one_process() { # PLAN OUT
    env -u SLURM_ARRAY_TASK_ID -u SLURM_JOB_ID "$BATCHSIM" sweep "$1" --out "$2" \
        --threads 1 --quiet >"$2.log" 2>&1 || { cat "$2.log"; die "one process: $1"; }
}
# The reports of two sweep folders, equal but for the wall-time metric.
same_report() { # A B
    "$BATCHSIM" report "$1" --json >"$1.report.json"
    "$BATCHSIM" report "$2" --json >"$2.report.json"
    python3 - "$1.report.json" "$2.report.json" <<'EOF'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
for r in (a, b):
    assert not r["missing"] and not r["failed"], r
    for g in r["groups"]:
        assert g["metrics"].pop("train_wall_s")["n"] == len(g["seeds"])
assert a == b, "reports differ"
print(f"  reports equal but for train_wall_s: {len(a['groups'])} groups, "
      f"{sum(len(g['seeds']) for g in a['groups'])} runs, {len(a['groups'][0]['metrics'])} metrics each")
EOF
    local n=0
    for f in "$1"/*/eval.json; do
        cmp -s "$f" "$2/$(basename "$(dirname "$f")")/eval.json" || die "$f differs"
        n=$((n + 1))
    done
    echo "  eval.json byte-identical: $n files"
}
marker_times() { # OUT -> "id mtime" lines of finished runs
    for m in "$1"/*/complete.json; do
        [ -f "$m" ] && echo "$(basename "$(dirname "$m")") $(stat -c %y "$m" "$(dirname "$m")/eval.json" | tr '\n' ' ')"
    done | sort
}

# ---- 1. the smoke plan as an array of 3 --------------------------------------
SMOKE=$ROOT/configs/sweeps/smoke.toml
say "1. sbatch --array=0-2 slurm-sweep.sh smoke.toml"
job=$(submit 0-2 "$SMOKE" "$WORK/out/array")
wait_job "$job"
check_job "$job"
say "   array job $job done: $(ls "$WORK"/out/array/*/complete.json | wc -l) runs complete"
one_process "$SMOKE" "$WORK/out/single"
say "   one process done"
same_report "$WORK/out/array" "$WORK/out/single"

# ---- 2. cancel / resubmit and requeue in the middle of a task ----------------
LONG=$WORK/long.toml
cat >"$LONG" <<'EOF'
# smoke.toml with longer runs: a task's second run is long enough to be
# stopped in its middle.
approaches = ["co-opt", "seq-accel"]
seeds = [0, 1]
[set]
"run.steps" = 16000
"run.envs" = 16
"sac.learning_starts" = 500
"sac.buffer_size" = 10000
"sac.updates_per_step" = 0.5
"run.validate_every" = 8000
"run.validate_episodes" = 200
[eval]
steps = 5000
episodes = 20
envs = 16
EOF
OUT=$WORK/out/long
mapfile -t ids < <("$BATCHSIM" sweep "$LONG" --list --json |
    python3 -c 'import json,sys; [print(r["id"]) for r in json.load(sys.stdin)]')
# Task K of 2 runs plan indices K and K + 2, in that order.
say "2. sbatch --array=0-1 over ${#ids[@]} longer runs (task 0: ${ids[0]}, ${ids[2]}; task 1: ${ids[1]}, ${ids[3]})"
job=$(submit 0-1 "$LONG" "$OUT")
# Stop each task as soon as its first run is complete (in its second run):
# task 1 by scancel, task 0 by requeue, whichever finishes first (the two
# run side by side, and one may be well ahead of the other).
cancelled= requeued=
for _ in $(seq 2400); do
    if [ -z "$cancelled" ] && [ -f "$OUT/${ids[1]}/complete.json" ]; then
        scancel "${job}_1"
        cancelled=1
        say "   scancel ${job}_1 in the middle of ${ids[3]} ($(ls "$OUT/${ids[3]}" 2>/dev/null | tr '\n' ' '))"
    fi
    if [ -z "$requeued" ] && [ -f "$OUT/${ids[0]}/complete.json" ]; then
        [ -f "$OUT/${ids[2]}/complete.json" ] && die "task 0's second run already finished"
        scontrol requeue "${job}_0"
        requeued=1
        say "   scontrol requeue ${job}_0 in the middle of ${ids[2]} ($(ls "$OUT/${ids[2]}" 2>/dev/null | tr '\n' ' '))"
    fi
    [ -n "$cancelled" ] && [ -n "$requeued" ] && break
    sleep 0.25
done
[ -n "$cancelled" ] && [ -n "$requeued" ] || die "no marker for ${ids[0]} or ${ids[1]} in 10 minutes"
before=$(marker_times "$OUT")
[ "$(echo "$before" | wc -l)" = 2 ] || die "expected 2 finished runs, got: $before"
for _ in $(seq 120); do
    st=$(squeue -h -j "${job}_1" -o %T 2>/dev/null || true)
    [ -z "$st" ] && break
    sleep 0.5
done
[ -z "$st" ] || die "task 1 still listed after scancel: $st"
# (The check above must see a cancelled task as a failure.)
(check_job "${job}_1") >/dev/null 2>&1 && die "check_job accepted the cancelled ${job}_1"
re=$(submit 1 "$LONG" "$OUT" --shard 1/2)
say "   resubmitted task 1 as job $re (sbatch --array=1 slurm-sweep.sh PLAN OUT --shard 1/2)"
wait_job "$re"
check_job "$re"
wait_job "$job"
check_job "${job}_0"
say "   requeued task 0 and resubmitted task 1 done"
after=$(marker_times "$OUT")
unchanged=$(comm -12 <(echo "$before") <(echo "$after") | wc -l)
[ "$unchanged" = 2 ] || die "finished runs were redone: before '$before', after '$after'"
echo "  the 2 runs finished before the stops kept their complete.json and eval.json (mtimes unchanged)"
grep -h "already complete, skipped" "$WORK"/log/batchsim-sweep-"$re"_1.out \
    "$WORK"/log/batchsim-sweep-"$job"_0.out | sed 's/^/  /'
[ "$(cat "$WORK"/log/batchsim-sweep-"$re"_1.out "$WORK"/log/batchsim-sweep-"$job"_0.out |
    grep -c "already complete, skipped")" = 2 ] ||
    die "the resubmitted and requeued tasks did not each skip their finished run"
one_process "$LONG" "$WORK/out/long-single"
say "   one process done"
same_report "$OUT" "$WORK/out/long-single"
rm -rf "$WORK/out" # the sweep folders; the logs stay for a look
say "PASSED: slurm-sweep.sh on Slurm $(slurmctld -V | awk '{print $2}') (array, scancel + resubmit, requeue)"
