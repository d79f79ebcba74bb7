#!/usr/bin/env bash
# Submits a sharded cito run to Slurm: cito-shards.sbatch as a job array, then
# cito-merge.sbatch to start after every task of it succeeded (afterok).
#
#   scripts/slurm/submit.sh SCENARIO OUT_DIR [cito run args…]
#   e.g.  CITO=$PWD/target/release/cito scripts/slurm/submit.sh \
#             data/scenarios/paper-quadratic-target.toml out \
#             --sampler closed-loop --paths 1000000 --seed 1
#
# Prints ARRAY_JOB_ID=… and MERGE_JOB_ID=… on stdout, the rest on stderr. The merged
# file is OUT_DIR/stats.parquet; the logs are OUT_DIR/cito-shards-ARRAYJOBID_I.log and
# OUT_DIR/cito-merge-MERGEJOBID.log.
# Environment: CITO (default `cito`), SHARDS (default 4), CPUS_PER_TASK (default: the
# #SBATCH line of cito-shards.sbatch), and sbatch's own input variables
# (SBATCH_PARTITION, SBATCH_ACCOUNT, SBATCH_TIMELIMIT, …), which apply to both jobs.
# The jobs run in the current directory: a relative SCENARIO, OUT_DIR or CITO is from
# here. OUT_DIR must not hold the parts or stats.parquet of an earlier run (refused).
# The cito args reach the job split on white space: one that holds white space is refused.
set -euo pipefail

die() {
    echo "submit.sh: $*" >&2
    exit 2
}

(($# >= 2)) || die "usage: $0 SCENARIO OUT_DIR [cito run args…]"
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
SCENARIO=$1
OUT_DIR=$2
shift 2
for a in "$@"; do
    [[ $a != *[[:space:]]* ]] || die "the cito argument '$a' holds white space, which CITO_ARGS cannot carry"
done
CITO_ARGS="$*"
CITO=${CITO:-cito}
SHARDS=${SHARDS:-4}

[[ -f $SCENARIO ]] || die "no scenario file $SCENARIO"
[[ $SHARDS =~ ^[1-9][0-9]*$ ]] || die "SHARDS=$SHARDS is not a whole number ≥ 1"
command -v sbatch >/dev/null || die "sbatch not found (is this a Slurm login node?)"
mkdir -p "$OUT_DIR"
shopt -s nullglob
old=("$OUT_DIR"/part-*.parquet "$OUT_DIR"/stats.parque[t])
((${#old[@]} == 0)) || die "$OUT_DIR already holds ${old[*]}: give an empty or new OUT_DIR"

cpus=()
[[ -z ${CPUS_PER_TASK:-} ]] || cpus=(--cpus-per-task="$CPUS_PER_TASK")
export CITO SCENARIO OUT_DIR CITO_ARGS SHARDS

# --parsable prints "JOBID" or "JOBID;CLUSTER".
array_job=$(sbatch --parsable --export=ALL --array="0-$((SHARDS - 1))" "${cpus[@]}" \
    --output="$OUT_DIR/cito-shards-%A_%a.log" "$here/cito-shards.sbatch")
array_job=${array_job%%;*}
echo "submit.sh: array job $array_job ($SHARDS shards of: $CITO run $SCENARIO $CITO_ARGS)" >&2
echo "ARRAY_JOB_ID=$array_job"
merge_job=$(sbatch --parsable --export=ALL --dependency="afterok:$array_job" \
    --output="$OUT_DIR/cito-merge-%j.log" "$here/cito-merge.sbatch")
merge_job=${merge_job%%;*}
echo "submit.sh: merge job $merge_job (after $array_job) writes $OUT_DIR/stats.parquet" >&2
echo "MERGE_JOB_ID=$merge_job"
