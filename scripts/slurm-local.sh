#!/usr/bin/env bash
# Starts a single-host Slurm (munge, slurmctld and one slurmd on this machine) for the
# Slurm integration test and benchmark. Needs root. Installs Debian's slurm-wlm pieces and
# munge when they are missing.
#
#   source scripts/slurm-local.sh        # exports SLURM_CONF; prints "slurm: up"
#   scripts/slurm-local.sh stop          # stops the daemons
#
# DRAGFLOW_SLURM_CPUS=N declares N CPUs on the node (default: nproc).
#
# Everything lives under $DRAGFLOW_SLURM_DIR (default /tmp/dragflow-slurm): the
# configuration, the state, the logs. In /etc it writes munge's key when there is none,
# and links /etc/slurm/slurm.conf to its configuration when there is no real one.
set -u
dir="${DRAGFLOW_SLURM_DIR:-/tmp/dragflow-slurm}"

slurm_stop() {
    for d in slurmd slurmctld; do
        [ -f "$dir/$d.pid" ] && kill "$(cat "$dir/$d.pid")" 2>/dev/null
    done
    [ -f "$dir/munged.pid" ] && kill "$(cat "$dir/munged.pid")" 2>/dev/null
    sleep 1
    return 0
}

if [ "${1:-}" = stop ]; then
    slurm_stop
    exit 0
fi

slurm_start() {
    if [ "$(id -u)" != 0 ]; then
        echo "slurm: not root, cannot start a local Slurm" >&2
        return 1
    fi
    if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
        || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
        export DEBIAN_FRONTEND=noninteractive
        (apt-get update -qq && apt-get install -y -qq --no-install-recommends \
            slurmctld slurmd slurm-client munge) >/dev/null 2>&1 \
            || { echo "slurm: could not install slurm-wlm and munge" >&2; return 1; }
    fi
    slurm_stop
    mkdir -p "$dir/state" "$dir/spool" "$dir/munge" /run/munge /var/log/munge /var/lib/munge
    if [ ! -s /etc/munge/munge.key ]; then
        mkdir -p /etc/munge
        mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null \
            || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null
    fi
    chown -R root:root /etc/munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null
    chmod 700 /etc/munge /var/log/munge /var/lib/munge
    chmod 755 /run/munge
    chmod 400 /etc/munge/munge.key
    munged --force --pid-file="$dir/munged.pid" 2>"$dir/munged.err" \
        || { echo "slurm: munged did not start: $(cat "$dir/munged.err")" >&2; return 1; }
    local host cpus mem
    host="$(hostname -s)"
    # DRAGFLOW_SLURM_CPUS declares more CPUs than the machine has (the Slurm benchmark:
    # slurmctld starts jobs once a second, so trivial tasks need many slots to keep up).
    cpus="${DRAGFLOW_SLURM_CPUS:-$(nproc)}"
    mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 1024 ))
    cat > "$dir/slurm.conf" <<CONF
ClusterName=dragflow-ci
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmdParameters=config_overrides
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MpiDefault=none
DefMemPerCPU=1024
MinJobAge=600
MaxArraySize=10001
MaxJobCount=100000
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0,default_queue_depth=1000
MessageTimeout=30
SlurmdTimeout=300
InactiveLimit=0
KillWait=5
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
    # slurmd refuses to start without a cgroup.conf on some builds even with linuxproc.
    printf 'CgroupPlugin=autodetect\nIgnoreSystemd=yes\n' > "$dir/cgroup.conf"
    export SLURM_CONF="$dir/slurm.conf"
    # Programs that do not pass SLURM_CONF on (srun inside a job submitted with a
    # cleaned environment, as Snakemake's plugin does) look in /etc/slurm: point it here,
    # unless a real configuration is there.
    if [ ! -e /etc/slurm/slurm.conf ] || [ -L /etc/slurm/slurm.conf ]; then
        mkdir -p /etc/slurm
        ln -sfn "$SLURM_CONF" /etc/slurm/slurm.conf
        ln -sfn "$dir/cgroup.conf" /etc/slurm/cgroup.conf 2>/dev/null || true
    fi
    slurmctld -c -f "$SLURM_CONF" 2>"$dir/slurmctld.err" \
        || { echo "slurm: slurmctld did not start: $(tail -3 "$dir/slurmctld.err" "$dir/slurmctld.log" 2>/dev/null)" >&2; return 1; }
    slurmd -f "$SLURM_CONF" 2>"$dir/slurmd.err" \
        || { echo "slurm: slurmd did not start: $(tail -3 "$dir/slurmd.err" "$dir/slurmd.log" 2>/dev/null)" >&2; return 1; }
    local i
    for i in $(seq 1 60); do
        if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
            echo "slurm: up ($host, $cpus CPUs, conf $SLURM_CONF)"
            return 0
        fi
        sleep 1
    done
    echo "slurm: the node did not become idle: $(sinfo 2>&1 | tail -2); $(tail -3 "$dir/slurmd.log" 2>/dev/null)" >&2
    return 1
}

slurm_start
