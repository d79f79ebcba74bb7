#!/bin/bash
# One shard of a cito run per task of a Slurm job array. cito-merge.sbatch, run after
# it, merges the parts into the file that the same run in one process writes, byte
# for byte.
#
# Submit both (scripts/slurm/submit.sh SCENARIO OUT_DIR [cito args…] does this):
#   export CITO=/path/to/cito SCENARIO=data/scenarios/paper-quadratic-target.toml \
#          OUT_DIR=$PWD/out CITO_ARGS="--sampler closed-loop --paths 1000000 --seed 1"
#   mkdir -p "$OUT_DIR"
#   ARRAY_JOB_ID=$(sbatch --parsable --export=ALL scripts/slurm/cito-shards.sbatch)
#   sbatch --dependency=afterok:$ARRAY_JOB_ID --export=ALL scripts/slurm/cito-merge.sbatch
#
# Environment (sbatch --export passes it; --export=ALL passes the submitting shell's):
#   CITO       the cito binary (default: `cito` on PATH)
#   SCENARIO   the scenario file (required); a relative path is from the job's working
#              directory (the submit directory unless --chdir)
#   OUT_DIR    where part-I.parquet is written (required; created if missing). It must be
#              on a file system that every node and the merge job see, and hold no
#              part-*.parquet of another run: the merge takes every part-*.parquet in it.
#   CITO_ARGS  the arguments of `cito run`, split on white space (no quoting)
#   SHARDS     the number of shards N (default: the array's task count)
#
# The shard index is the array index, so the indices must be 0..N-1: for 8 shards,
# `sbatch --array=0-7 …` (options on the sbatch command line override the #SBATCH
# lines below); `--array=0-7%2` runs at most 2 at once. To rerun only failed shards
# of N, give N: `SHARDS=8 sbatch --array=2,5 --export=ALL …` (then merge again).
# Without --threads in CITO_ARGS, cito gets --threads $SLURM_CPUS_PER_TASK (it would
# otherwise start one thread per core of the node). --threads is not recorded in the
# output; SCENARIO is recorded as given, so a single-process run to compare with must
# name the scenario with the same string.
# The log (stdout and stderr) of each task is cito-shards-JOBID_INDEX.log in the
# working directory; cito's line "shard I/N (the index from SLURM_ARRAY_TASK_ID)" is in it.
#SBATCH --job-name=cito-shards
#SBATCH --array=0-3
#SBATCH --cpus-per-task=4
#SBATCH --output=cito-shards-%A_%a.log
set -euo pipefail

die() {
    echo "cito-shards.sbatch: $*" >&2
    exit 2
}

[[ -n ${SCENARIO:-} ]] || die "SCENARIO is not set: submit with SCENARIO=FILE and OUT_DIR=DIR in the environment (see the top of this file)"
[[ -n ${OUT_DIR:-} ]] || die "OUT_DIR is not set: submit with SCENARIO=FILE and OUT_DIR=DIR in the environment (see the top of this file)"
[[ -n ${SLURM_ARRAY_TASK_ID:-} && -n ${SLURM_ARRAY_TASK_COUNT:-} ]] ||
    die "not a task of a job array: submit with sbatch (the #SBATCH --array line, or --array=0-N-1)"
CITO=${CITO:-cito}
CITO_ARGS=${CITO_ARGS:-}
SHARDS=${SHARDS:-$SLURM_ARRAY_TASK_COUNT}

threads=()
if [[ " $CITO_ARGS " != *" --threads"[=\ ]* && -n ${SLURM_CPUS_PER_TASK:-} ]]; then
    threads=(--threads "$SLURM_CPUS_PER_TASK")
fi

mkdir -p "$OUT_DIR"
echo "cito-shards: array job ${SLURM_ARRAY_JOB_ID:-?}, index $SLURM_ARRAY_TASK_ID, $SHARDS shards, on $(hostname -s)"
# shellcheck disable=SC2086 # CITO_ARGS is split on purpose
"$CITO" run "$SCENARIO" $CITO_ARGS "${threads[@]}" \
    --shard "auto/$SHARDS" --out "$OUT_DIR/part-$SLURM_ARRAY_TASK_ID.parquet"
