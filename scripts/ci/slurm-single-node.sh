#!/usr/bin/env bash
# CI: a real one-node Slurm cluster runs a sharded cito run through scripts/slurm/.
#
#   scripts/ci/slurm-single-node.sh CITO_BINARY
#
# As root. Installs slurm-wlm and munge (Debian's) with apt-get when slurmctld is
# missing. Starts munged, slurmctld and slurmd with every file (key, socket, config,
# state, spool, pids, logs) in a new temp dir and on ports found free, submits
# scripts/slurm/submit.sh (cito-shards.sbatch as an array of 4 shards, then
# cito-merge.sbatch with afterok), waits for both, and cmp's the merged file with the
# same run in one process. Checks that each shard's log says its index came from
# SLURM_ARRAY_TASK_ID. On exit, failed or not, cancels the jobs and stops every process
# it started (found by a marker in their environment); the temp dir is removed on
# success and kept on failure.
set -euo pipefail
export PATH=/usr/sbin:/usr/bin:/sbin:/bin:$PATH

say() { echo "slurm single-node: $*"; }
die() {
    echo "slurm single-node: FAIL: $*" >&2
    exit 1
}

[[ $# -eq 1 ]] || {
    echo "usage: $0 CITO_BINARY" >&2
    exit 2
}
[[ -f $1 && -x $1 ]] || die "no executable $1"
[[ $(id -u) -eq 0 ]] || die "must run as root (slurmd runs the jobs as root here)"
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
# Relative to $REPO, the jobs' working directory and the single run's: cito.command
# records the path as given, so both must name it the same way.
SCENARIO=data/scenarios/paper-quadratic-target.toml
ARGS=(--sampler closed-loop --paths 2000 --steps 50 --seed 3 --block 8)
SHARDS=4
[[ -f $REPO/$SCENARIO ]] || die "no $REPO/$SCENARIO"

started=$SECONDS
WORK=$(mktemp -d /tmp/cito-slurm-ci.XXXXXX)
# munged wants execute permission for all on its socket's directory and its parents.
chmod 0755 "$WORK"
mkdir -p "$WORK"/{munge,state,spool,log,bin,out,single}
# Every process started from here on carries this in its environment (slurmstepd and
# the jobs too: sbatch --export=ALL): the clean-up finds them by it.
export CITO_SLURM_CI_RUN=$WORK
job_ids=()
daemons=() # "NAME:PID"

# PIDs other than this shell whose environment holds CITO_SLURM_CI_RUN=$WORK.
marked_pids() {
    local d p
    for d in /proc/[0-9]*; do
        p=${d#/proc/}
        [[ $p != "$$" && $p != "$BASHPID" ]] || continue
        grep -qzx "CITO_SLURM_CI_RUN=$WORK" "$d/environ" 2>/dev/null && echo "$p"
    done
    return 0
}

alive() { kill -0 "$1" 2>/dev/null; }

# True while a slurm* or munged process has exited but is not yet reaped.
zombie_daemons() {
    local d stat
    for d in /proc/[0-9]*; do
        read -r stat 2>/dev/null <"$d/stat" || continue
        [[ $stat =~ ^[0-9]+\ \((slurm[a-z]*|munged)\)\ Z ]] && return 0
    done
    return 1
}

stop_pid() { # PID: TERM, up to 10 s, then KILL
    local i
    alive "$1" || return 0
    kill -TERM "$1" 2>/dev/null || true
    for ((i = 0; i < 100; i++)); do
        alive "$1" || return 0
        sleep 0.1
    done
    kill -KILL "$1" 2>/dev/null || true
}

cleanup() {
    local rc=$? entry p left i
    set +e
    trap - EXIT INT TERM
    if ((${#job_ids[@]} > 0)) && [[ -n ${SLURM_CONF:-} ]]; then
        scancel "${job_ids[@]}" 2>/dev/null
    fi
    # slurmd before slurmctld, munged last (both daemons talk to it while stopping).
    for entry in "${daemons[@]}"; do
        [[ $entry == munged:* ]] || stop_pid "${entry#*:}"
    done
    for p in $(marked_pids); do # slurmstepd and job processes, if any
        [[ $(cat "/proc/$p/comm" 2>/dev/null) == munged ]] || stop_pid "$p"
    done
    for p in $(marked_pids); do stop_pid "$p"; done
    wait 2>/dev/null
    # A job's slurmstepd is re-parented to init, which reaps it a moment after it exits.
    for ((i = 0; i < 50; i++)); do
        zombie_daemons || break
        sleep 0.1
    done
    left=$(marked_pids)
    if [[ -n $left ]]; then
        echo "slurm single-node: FAIL: processes still running after the clean-up:" >&2
        for p in $left; do echo "  $p $(tr '\0' ' ' <"/proc/$p/cmdline" 2>/dev/null)" >&2; done
        rc=1
    fi
    if ((rc == 0)); then
        rm -rf "$WORK"
    else
        echo "slurm single-node: kept $WORK (logs in $WORK/log and $WORK/out)" >&2
    fi
    exit "$rc"
}
trap cleanup EXIT
trap 'echo "slurm single-node: FAIL: interrupted" >&2; exit 130' INT
trap 'echo "slurm single-node: FAIL: terminated" >&2; exit 143' TERM

show_logs() {
    local f
    for f in "$WORK"/log/* "$WORK"/out/*.log; do
        [[ -f $f ]] || continue
        echo "----- $f (last 40 lines)" >&2
        tail -n 40 "$f" >&2
    done
}
fail() { # MESSAGE: the daemons' and jobs' logs, then die
    show_logs
    die "$1"
}

# ------------------------------------------------------------------ install
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null ||
    ! command -v munged >/dev/null || ! command -v sbatch >/dev/null; then
    say "installing slurm-wlm and munge with apt-get"
    t0=$SECONDS
    guard=
    # Keeps the packages' postinst from starting the system's munged, slurmctld and
    # slurmd (the usual container policy; left alone where one exists).
    if [[ ! -e /usr/sbin/policy-rc.d ]]; then
        printf '#!/bin/sh\nexit 101\n' >/usr/sbin/policy-rc.d
        chmod 0755 /usr/sbin/policy-rc.d
        guard=1
    fi
    ok=1
    {
        apt-get update -q &&
            DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurm-wlm munge
    } >"$WORK/log/apt.log" 2>&1 || ok=
    [[ -z $guard ]] || rm -f /usr/sbin/policy-rc.d
    [[ -n $ok ]] || {
        tail -n 30 "$WORK/log/apt.log" >&2
        die "apt-get install slurm-wlm munge failed"
    }
    say "installed in $((SECONDS - t0)) s"
    started=$SECONDS
fi

CITO=$(realpath "$1")
"$CITO" --version >/dev/null || die "$CITO --version failed"

# ------------------------------------------------------------------ munged
mungekey -c -k "$WORK/munge/munge.key"
MUNGE_SOCKET=$WORK/munge/munge.socket
munged -F --socket="$MUNGE_SOCKET" --key-file="$WORK/munge/munge.key" \
    --pid-file="$WORK/munge/munged.pid" --log-file="$WORK/log/munged.log" \
    --seed-file="$WORK/munge/munged.seed" >"$WORK/log/munged.out" 2>&1 &
daemons+=("munged:$!")
for ((i = 0; i < 100; i++)); do
    munge -n -S "$MUNGE_SOCKET" 2>/dev/null | unmunge -S "$MUNGE_SOCKET" >/dev/null 2>&1 && break
    alive "${daemons[0]#*:}" || fail "munged exited"
    sleep 0.1
done
((i < 100)) || fail "munged does not answer on $MUNGE_SOCKET"

# ------------------------------------------------------------------ slurm.conf
HOST=$(hostname -s)
CPUS=$(nproc)
port_free() { ! (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }
CTLD_PORT=
for ((p = 20000 + ($$ % 500) * 20; p < 40000; p += 2)); do
    if port_free "$p" && port_free "$((p + 1))"; then
        CTLD_PORT=$p
        break
    fi
done
[[ -n $CTLD_PORT ]] || die "no two free ports for slurmctld and slurmd"
SLURMD_PORT=$((CTLD_PORT + 1))
export SLURM_CONF=$WORK/slurm.conf
# NodeAddr and the controller's address are 127.0.0.1: nothing depends on how the
# host name resolves. config_overrides: the node counts as configured (CPUs=nproc)
# whatever slurmd detects. proctrack/linuxproc, task/none and jobacct_gather/none need
# no cgroup.
cat >"$SLURM_CONF" <<EOF
ClusterName=cito-ci
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$MUNGE_SOCKET
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
ReturnToService=2
SlurmdParameters=config_overrides
MailProg=/bin/true
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=1000 State=UNKNOWN
PartitionName=ci Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
say "$(sinfo --version), $(munged --version 2>&1 | head -n 1)"

# ------------------------------------------------------------------ slurmctld, slurmd
slurmctld -D -i >"$WORK/log/slurmctld.out" 2>&1 &
daemons=("slurmctld:$!" "${daemons[@]}")
for ((i = 0; i < 300; i++)); do
    scontrol ping 2>/dev/null | grep -q 'is UP' && break
    alive "${daemons[0]#*:}" || fail "slurmctld exited"
    sleep 0.2
done
((i < 300)) || fail "slurmctld does not answer (60 s)"
slurmd -D -N "$HOST" >"$WORK/log/slurmd.out" 2>&1 &
daemons=("slurmd:$!" "${daemons[@]}")
for ((i = 0; i < 300; i++)); do
    state=$(sinfo -h -N -n "$HOST" -o %t 2>/dev/null || true)
    [[ $state == idle ]] && break
    [[ $state != *drain* && $state != inval* && $state != *fail* ]] ||
        fail "node $HOST is $state: $(sinfo -h -R 2>/dev/null)"
    alive "${daemons[0]#*:}" || fail "slurmd exited"
    sleep 0.2
done
((i < 300)) || fail "node $HOST not idle after 60 s (state: ${state:-none})"
say "cluster up in $((SECONDS - started)) s: node $HOST idle, $CPUS CPUs, ports $CTLD_PORT/$SLURMD_PORT"

# ------------------------------------------------------------------ the jobs
t0=$SECONDS
ids=$(cd "$REPO" && CITO=$CITO SHARDS=$SHARDS CPUS_PER_TASK=1 \
    scripts/slurm/submit.sh "$SCENARIO" "$WORK/out" "${ARGS[@]}") || fail "submit.sh failed"
ARRAY_JOB_ID=$(sed -n 's/^ARRAY_JOB_ID=//p' <<<"$ids")
MERGE_JOB_ID=$(sed -n 's/^MERGE_JOB_ID=//p' <<<"$ids")
[[ $ARRAY_JOB_ID =~ ^[0-9]+$ && $MERGE_JOB_ID =~ ^[0-9]+$ ]] || fail "submit.sh printed no job ids: $ids"
job_ids=("$ARRAY_JOB_ID" "$MERGE_JOB_ID")

# JOBID: waits (at most until $deadline) until every task of the job is in a final
# state; fails, with the logs, unless all COMPLETED.
deadline=$((SECONDS + 300))
wait_job() {
    local info states s
    while :; do
        info=$(scontrol -o show job "$1" 2>&1) || fail "scontrol show job $1: $info"
        states=$(grep -o 'JobState=[A-Z_]*' <<<"$info" | cut -d= -f2 | sort -u | tr '\n' ' ')
        [[ -n $states ]] || fail "scontrol show job $1 gives no JobState: $info"
        if [[ $info == *DependencyNeverSatisfied* ]]; then
            fail "job $1 will never start (DependencyNeverSatisfied)"
        fi
        local final=1
        for s in $states; do
            case $s in
            PENDING | RUNNING | CONFIGURING | COMPLETING | REQUEUED | RESIZING | SUSPENDED) final= ;;
            esac
        done
        if [[ -n $final ]]; then
            [[ $states == "COMPLETED " ]] || {
                echo "$info" >&2
                fail "job $1 ended $states"
            }
            return 0
        fi
        ((SECONDS < deadline)) || {
            echo "$info" >&2
            fail "job $1 not done after 300 s (states: $states)"
        }
        sleep 1
    done
}
wait_job "$ARRAY_JOB_ID"
wait_job "$MERGE_JOB_ID"
job_ids=() # all done: nothing to cancel
say "array job $ARRAY_JOB_ID ($SHARDS shards) and merge job $MERGE_JOB_ID completed in $((SECONDS - t0)) s"

for ((k = 0; k < SHARDS; k++)); do
    log=$WORK/out/cito-shards-${ARRAY_JOB_ID}_$k.log
    [[ -f $log ]] || fail "no log $log"
    grep -qF "shard $k/$SHARDS (the index from SLURM_ARRAY_TASK_ID)" "$log" ||
        fail "$log does not say shard $k/$SHARDS came from SLURM_ARRAY_TASK_ID"
done
[[ -f $WORK/out/stats.parquet ]] || fail "the merge job wrote no $WORK/out/stats.parquet"

# ------------------------------------------------------------------ the same run in one process
(cd "$REPO" && "$CITO" --quiet run "$SCENARIO" "${ARGS[@]}" --out "$WORK/single/stats.parquet") ||
    die "the single-process run failed"
cmp "$WORK/out/stats.parquet" "$WORK/single/stats.parquet" ||
    die "the merged file differs from the single-process run's"
say "merged == single (cmp)"
say "done in $((SECONDS - started)) s (without the install)"
