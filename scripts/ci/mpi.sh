#!/usr/bin/env bash
# CI: the `mpi` build runs across 1, 2, 3 and 4 Open MPI ranks and writes the bytes of
# the one-process run.
#
#   scripts/ci/mpi.sh
#
# Installs Debian's Open MPI and libclang (rsmpi's bindgen) with apt-get when mpicc,
# mpirun or libclang is missing (as root), lints and builds the mpi build
# (`cargo build --features mpi`, target/debug/cito; target/release is left alone), then
# cmp's, for the weighted sampler (bootstrap with the default threshold, guided with
# resampling at every step) and for free and closed-loop runs, every `mpirun -n R`
# file with the same binary's run in one process. Checks the refusals under mpirun
# (--shard, a non-systematic resampler, --tempering) and that cmp sees a run of another seed.
set -euo pipefail
export PATH=/usr/sbin:/usr/bin:/sbin:/bin:$PATH

say() { echo "mpi: $*"; }
die() {
    echo "mpi: FAIL: $*" >&2
    exit 1
}

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
cd "$REPO"
started=$SECONDS
if ! command -v mpirun >/dev/null || ! command -v mpicc >/dev/null ||
    ! compgen -G "/usr/lib/llvm-*/lib/libclang*.so*" >/dev/null; then
    [[ $(id -u) -eq 0 ]] || die "Open MPI or libclang is missing and this is not root: apt-get install libopenmpi-dev openmpi-bin libclang-dev"
    say "installing Open MPI and libclang from Debian"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends libopenmpi-dev openmpi-bin libclang-dev >/dev/null
fi
say "$(mpirun --version | head -1)"
cargo clippy -p cito-cli --features mpi --all-targets -- -D warnings
# The dev profile without debug info: the release build of cito-cli alone takes ~17 min
# here, and its dependencies rebuild too (other features than the tests' build). The
# comparison is between runs of this one binary, so the profile does not matter to it.
CARGO_PROFILE_DEV_DEBUG=0 cargo build --features mpi
CITO=$REPO/target/debug/cito
# Open MPI refuses root without these; --oversubscribe lets 3 and 4 ranks share 2 cores.
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
MPIRUN=(mpirun --oversubscribe)

WORK=$(mktemp -d /tmp/cito-mpi-ci.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"
cp -r "$REPO/data" data

# check NAME RANKS... -- cito run ARGS: the one-process file, then each rank count's.
check() {
    local name=$1
    shift
    local ranks=()
    while [[ $1 != -- ]]; do
        ranks+=("$1")
        shift
    done
    shift
    "$CITO" --quiet run "$@" --out "$name-one.parquet"
    local r
    for r in "${ranks[@]}"; do
        "${MPIRUN[@]}" -n "$r" "$CITO" --quiet run "$@" --out "$name-$r.parquet"
        cmp "$name-one.parquet" "$name-$r.parquet" || die "$name: mpirun -n $r differs from one process"
    done
    say "$name: mpirun -n ${ranks[*]} give the bytes of one process"
}

BARRIER=data/scenarios/paper-log-barrier.toml
TARGET=data/scenarios/paper-quadratic-target.toml
check weighted-bootstrap 1 2 3 4 -- $BARRIER --sampler weighted --paths 3000 --steps 60 --seed 5 --block 128
check weighted-guided 1 2 4 -- $TARGET --sampler weighted --proposal guided --paths 2000 --steps 40 \
    --seed 6 --block 64 --resample-threshold 1
check free 2 4 -- $TARGET --sampler free --paths 2000 --steps 30 --seed 7 --block 8
check closed-loop 2 3 -- $TARGET --sampler closed-loop --paths 2000 --steps 30 --seed 8 --block 8

# cmp does see a difference: another seed.
"${MPIRUN[@]}" -n 2 "$CITO" --quiet run $BARRIER --sampler weighted --paths 3000 --steps 60 \
    --seed 99 --block 128 --out other-seed.parquet
if cmp -s weighted-bootstrap-one.parquet other-seed.parquet; then
    die "a run of another seed gave the same bytes"
fi

# refused ARGS...: exit 2 under mpirun -n 2, a message on stderr, no output file.
refused() {
    local status=0
    "${MPIRUN[@]}" -n 2 "$CITO" run "$@" --out refused.parquet >refused.log 2>&1 || status=$?
    [[ $status -ne 0 ]] || die "mpirun -n 2 cito run $* was not refused"
    grep -q "error:" refused.log || die "no error message for $*: $(cat refused.log)"
    [[ ! -e refused.parquet ]] || die "a refused run wrote refused.parquet"
}
refused $BARRIER --sampler weighted --paths 300 --steps 5 --seed 1 --shard 0/2
refused $BARRIER --sampler weighted --paths 300 --steps 5 --seed 1 --resampler multinomial
refused $BARRIER --sampler weighted --paths 300 --steps 5 --seed 1 --tempering 0.5
grep -q -- "--tempering" refused.log || die "the --tempering refusal does not name the flag: $(cat refused.log)"
say "refusals: --shard, --resampler multinomial and --tempering under mpirun"
say "passed in $((SECONDS - started)) s"
