#!/bin/bash
# batchsim sweep as a Slurm job array: one shard per array task (docs/SWEEPS.md).
#
#   sbatch --array=0-14 configs/cluster/slurm-sweep.sh configs/sweeps/paper.toml runs/paper
#
# The array size is the shard count N (any N; task K runs the plan's runs with
# index i mod N == K; `batchsim sweep PLAN --list` shows them). batchsim reads
# SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT itself, so `--array=1-15` works
# too. OUT must be on a filesystem every node sees. Re-submitting the same array
# (or a requeue after pre-emption, `scontrol requeue JOB_K`) skips finished runs
# and continues the rest: on the SIGTERM that Slurm sends at the time limit or
# on pre-emption, batchsim saves the running runs' checkpoints and exits 143,
# and --resume-incomplete (given below) continues them bit-identically. To run
# one task K of an N-task array again on its own (after `scancel JOB_K`, say),
# give its shard: a one-task array alone would be shard 0/1, every run.
# Arguments after OUT go to `batchsim sweep`:
#
#   sbatch --array=K configs/cluster/slurm-sweep.sh PLAN OUT --shard K/N
# A task exits 1 if some of its runs failed (see OUT/<run id>/error.txt), 2 on
# bad input, 143 when stopped by SIGTERM (its checkpoints saved). Afterwards:
#
#   sbatch --dependency=afterany:<jobid> --wrap "batchsim report runs/paper --out runs/paper/report.md"
#
#SBATCH --job-name=batchsim-sweep
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --output=slurm-%x-%A_%a.out
set -euo pipefail

PLAN=${1:?usage: sbatch --array=0-<N-1> slurm-sweep.sh PLAN OUT_DIR}
OUT=${2:?usage: sbatch --array=0-<N-1> slurm-sweep.sh PLAN OUT_DIR}
BATCHSIM=${BATCHSIM:-batchsim}   # path of the binary (e.g. target/release/batchsim)

exec "$BATCHSIM" sweep "$PLAN" --out "$OUT" --threads "${SLURM_CPUS_PER_TASK:-0}" --quiet --resume-incomplete "${@:3}"
