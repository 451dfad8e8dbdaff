#!/bin/bash
# `make cluster-test`: a real single-node Slurm cluster on this machine, the focus-scan archive
# reduced across it as a job array (pipelines/slurm-array.sh) with the dependent `cmws merge`,
# and the merged tables compared with a single run's. Installs slurm-wlm and munge from the
# Debian packages when missing (as root), starts munged, slurmctld and slurmd (2 CPUs) with a
# configuration of their own under the work folder, and stops them on exit.
#
#   pipelines/slurm-cluster-test.sh [CMWS_BINARY] [WORK_DIR]
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
cmws=$(realpath "${1:-$repo/target/release/cmws}")
work=$(realpath -m "${2:-$repo/reports/cluster-test}")
shards=3

if ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    echo "installing slurm-wlm and munge" >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi

rm -rf "$work"
mkdir -p "$work"/{state,spool,log,run}
host=$(hostname -s)
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<EOF
ClusterName=cmws-test
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/run/slurmctld.pid
SlurmdPidFile=$work/run/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
ReturnToService=2
MpiDefault=none
NodeName=$host CPUs=2 RealMemory=4096 State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF

# munge: a key of its own if the machine has none, the daemon run as its user
if [ ! -s /etc/munge/munge.key ]; then
    mkdir -p /etc/munge
    dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
fi
chown munge:munge /etc/munge/munge.key /etc/munge
chmod 400 /etc/munge/munge.key
mkdir -p /run/munge /var/lib/munge /var/log/munge
chown munge:munge /run/munge /var/lib/munge /var/log/munge
started_munge=0
if ! munge -n >/dev/null 2>&1; then
    runuser -u munge -- munged
    started_munge=1
fi

stop() {
    [ -f "$work/run/slurmd.pid" ] && kill "$(cat "$work/run/slurmd.pid")" 2>/dev/null || true
    [ -f "$work/run/slurmctld.pid" ] && kill "$(cat "$work/run/slurmctld.pid")" 2>/dev/null || true
    if [ "$started_munge" = 1 ]; then
        pkill -u munge munged 2>/dev/null || true
    fi
}
trap stop EXIT

slurmctld
slurmd
for _ in $(seq 60); do
    if sinfo -h -o %t 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then break; fi
    sleep 1
done
sinfo

echo "simulating the focus-scan archive" >&2
"$cmws" --no-progress simulate "$repo/data/scenarios/defocus-scan.toml" --out "$work/archive"
pipeline=$repo/pipelines/defocus-scan.toml

# the array, then the merge once every task has succeeded
export PATH=$(dirname "$cmws"):$PATH
array=$(sbatch --parsable --array=1-$shards --export=ALL --chdir="$work" \
    --output="$work/log/shard-%a.out" \
    "$repo/pipelines/slurm-array.sh" "$pipeline" "$work/archive" "$work/out" --skip focus-fit)
merge=$(sbatch --parsable --dependency=afterok:"$array" --export=ALL --chdir="$work" \
    --output="$work/log/merge.out" \
    --wrap "cmws --no-progress merge $work/out/shard-*-of-$shards --out $work/out/merged")
echo "submitted array $array and merge $merge" >&2
for _ in $(seq 600); do
    if [ -z "$(squeue -h -j "$array,$merge" 2>/dev/null)" ]; then break; fi
    sleep 1
done
sacct_state=$(scontrol show job "$merge" 2>/dev/null | grep -o 'JobState=[A-Z]*' || true)
echo "merge job: ${sacct_state:-gone}" >&2
cat "$work"/log/*.out
[ -f "$work/out/merged/manifest.json" ] || { echo "the merge produced nothing" >&2; exit 1; }

"$cmws" --no-progress reduce "$pipeline" --input "$work/archive" --skip focus-fit \
    --out "$work/out/single"
for t in frames stacks jitter; do
    cmp "$work/out/single/$t.parquet" "$work/out/merged/$t.parquet"
    echo "$t.parquet: the merged shards' bytes are the single run's"
done
echo "cluster test passed: $shards shards on Slurm, merged, equal a single run"
