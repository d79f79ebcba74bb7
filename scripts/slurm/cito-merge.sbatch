#!/bin/bash
# Merges the parts that cito-shards.sbatch wrote into $OUT_DIR/stats.parquet: the same
# bytes as the run in one process. Submit it to start once every task of the array
# has succeeded:
#   sbatch --dependency=afterok:$ARRAY_JOB_ID --export=ALL scripts/slurm/cito-merge.sbatch
# (scripts/slurm/submit.sh submits both). If a shard failed, this job never starts
# (squeue shows it pending with reason DependencyNeverSatisfied; scancel it). Rerun the
# failed indices only (`SHARDS=N sbatch --array=2,5 --export=ALL … cito-shards.sbatch`)
# and submit this again after that array.
#
# Environment: CITO (default `cito`), OUT_DIR (required: the shards' OUT_DIR).
# Log: cito-merge-JOBID.log in the working directory.
#SBATCH --job-name=cito-merge
#SBATCH --cpus-per-task=1
#SBATCH --output=cito-merge-%j.log
set -euo pipefail

die() {
    echo "cito-merge.sbatch: $*" >&2
    exit 2
}

[[ -n ${OUT_DIR:-} ]] || die "OUT_DIR is not set: submit with OUT_DIR=DIR in the environment (see the top of this file)"
CITO=${CITO:-cito}
shopt -s nullglob
parts=("$OUT_DIR"/part-*.parquet)
((${#parts[@]} > 0)) || die "no part-*.parquet in OUT_DIR=$OUT_DIR"

echo "cito-merge: ${#parts[@]} parts in $OUT_DIR, on $(hostname -s)"
"$CITO" merge "${parts[@]}" --out "$OUT_DIR/stats.parquet"
