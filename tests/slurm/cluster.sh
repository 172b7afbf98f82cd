#!/usr/bin/env bash
# A single-node Slurm cluster (slurmctld and slurmd on this machine, munge
# for authentication), the guide's array job for the quickstart recipe in 4
# shards with the merge as a dependent job (tools/slurm/submit.sh), and the
# check that the dataset is byte-identical to one process's.
#
#   tests/slurm/cluster.sh GEN WORKDIR
#
# GEN: a built gen-dataset; WORKDIR: an empty folder. Needs root and
# Debian's slurm-wlm (slurmctld, slurmd, munge). Run by tests/slurm.rs.
set -euo pipefail
GEN=$(realpath "$1") WORK=$(realpath "$2")
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}   # wgpu's, in the jobs too
cd "$(dirname "$0")/../.."
host=$(hostname -s)
mkdir -p "$WORK/spool" "$WORK/state" "$WORK/log" "$WORK/munge"
export SLURM_CONF="$WORK/slurm.conf"
cat > "$SLURM_CONF" <<CONF
ClusterName=activetouch-test
SlurmctldHost=$host
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/builtin
MpiDefault=none
ReturnToService=2
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
MinJobAge=3600
NodeName=$host CPUs=$(nproc) State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
# munge: its own key and socket in WORKDIR, so a system munged is left alone.
dd if=/dev/urandom of="$WORK/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$WORK/munge/munge.key"
export MUNGE_SOCKET="$WORK/munge/socket"
munged --force --key-file="$WORK/munge/munge.key" --socket="$MUNGE_SOCKET" \
    --pid-file="$WORK/munge/munged.pid" --log-file="$WORK/munge/munged.log" \
    --seed-file="$WORK/munge/seed"
cat >> "$SLURM_CONF" <<CONF
AuthInfo=socket=$MUNGE_SOCKET
CONF
cleanup() {
    for p in slurmd slurmctld; do
        [ -f "$WORK/$p.pid" ] && kill "$(cat "$WORK/$p.pid")" 2>/dev/null || true
    done
    [ -f "$WORK/munge/munged.pid" ] && kill "$(cat "$WORK/munge/munged.pid")" 2>/dev/null || true
}
trap cleanup EXIT
slurmctld -c -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 60); do
    sinfo -h -o %T 2>/dev/null | grep -q idle && break
    sleep 1
done
echo "== sinfo"; sinfo

OUT="$WORK/slurm/dataset"
echo "== submitting the array job and its merge"
read -r array merge < <(GEN="$GEN" RECIPE=datasets/quickstart.toml OUT="$OUT" LOGS="$WORK/log" \
    tools/slurm/submit.sh --array=0-3 --cpus-per-task=1)
echo "array job $array, merge job $merge"
for _ in $(seq 600); do
    [ -z "$(squeue -h -j "$array,$merge" 2>/dev/null)" ] && break
    sleep 1
done
echo "== job states"
scontrol -o show job | while read -r line; do
    for key in JobId ArrayJobId ArrayTaskId JobName JobState ExitCode; do
        grep -o "\b$key=[^ ]*" <<< "$line" || true
    done | paste -sd' '
done
if scontrol -o show job | grep -o 'JobState=[A-Z_]*' | grep -vq COMPLETED; then
    echo "a job did not complete:"; tail -n 20 "$WORK"/log/*.out "$WORK"/log/slurmctld.log || true
    exit 1
fi
echo "== one process"
"$GEN" --recipe datasets/quickstart.toml --out "$WORK/one/dataset" > /dev/null
if diff -r "$WORK/one/dataset" "$OUT" > "$WORK/diff.txt"; then
    echo "identical: $(find "$OUT" -type f | wc -l) files, the 4-task array's dataset and one process's"
else
    echo "the array's dataset differs from one process's:"; head -20 "$WORK/diff.txt"; exit 1
fi
