#!/usr/bin/env bash
# Starts a one-node Slurm cluster on this machine from Debian's packages (slurm-wlm, munge), for the Slurm tests.
# Needs root. Everything lives under $LFD_SLURM_DIR (default /tmp/lfd-slurm); prints the `export SLURM_CONF=...`
# line that the clients (sbatch, squeue, scancel) need. Started again, it replaces only the daemons it started
# (those reading its own slurm.conf); `down.sh` stops them again. The daemons hold none of the caller's standard
# streams open, so a caller reading this script's output through a pipe is not kept waiting by them.
set -euo pipefail
dir="${LFD_SLURM_DIR:-/tmp/lfd-slurm}"
if [ "$(id -u)" -ne 0 ]; then
  echo "tests/slurm/up.sh: must run as root (it starts munged, slurmctld and slurmd)" >&2
  exit 3
fi
# pgrep/pkill (procps) start and stop the daemons; minimal images may lack them.
if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1 || ! command -v pkill >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge procps >/dev/null; } ||
      { echo "tests/slurm/up.sh: cannot install slurm-wlm and munge" >&2; exit 3; }
  else
    echo "tests/slurm/up.sh: slurm-wlm and munge are not installed and there is no apt-get" >&2
    exit 3
  fi
fi
mkdir -p "$dir"/{state,spool,log,run}
host="$(hostname -s 2>/dev/null || cut -d. -f1 /proc/sys/kernel/hostname)"
cpus="$(nproc)"
# Leave a little memory to the system; the node offers the rest to jobs.
mem_mb="$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)"
cat >"$dir/slurm.conf" <<CONF
ClusterName=lfd-test
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldPort=${LFD_SLURM_PORT:-6817}
SlurmdPort=$(( ${LFD_SLURM_PORT:-6817} + 1 ))
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
ReturnToService=2
MinJobAge=600
KillWait=5
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$dir/slurm.conf"
# munged: the Debian package ships a key; make one where it is missing.
if ! pgrep -x munged >/dev/null 2>&1; then
  [ -s /etc/munge/munge.key ] || { dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null; }
  chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
  mkdir -p /run/munge /var/log/munge /var/lib/munge && chown munge:munge /run/munge /var/log/munge /var/lib/munge
  { su -s /bin/sh munge -c "/usr/sbin/munged" || /usr/sbin/munged --force; } </dev/null >>"$dir/log/munged.out" 2>&1
  touch "$dir/run/munged.ours"
fi
pkill -f "slurmctld -f $SLURM_CONF" 2>/dev/null || true
pkill -f "slurmd -f $SLURM_CONF" 2>/dev/null || true
sleep 0.5
slurmctld -f "$SLURM_CONF" -c </dev/null >>"$dir/log/slurmctld.out" 2>&1
slurmd -f "$SLURM_CONF" </dev/null >>"$dir/log/slurmd.out" 2>&1
# Ready when the node takes jobs.
for _ in $(seq 1 60); do
  if sinfo -h -o '%t' 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then
    echo "export SLURM_CONF=$SLURM_CONF"
    exit 0
  fi
  sleep 0.5
done
echo "tests/slurm/up.sh: the node did not become idle; see $dir/log" >&2
sinfo >&2 || true
exit 4
