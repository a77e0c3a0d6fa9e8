#!/usr/bin/env bash
# Stops the one-node cluster that up.sh started: cancels what is left in its queue and waits (up to 20 s) for the
# jobs to end, then stops its slurmctld and slurmd (those reading its slurm.conf; killed if they linger past 10 s),
# and munged when up.sh was the one to start it. Safe to run when nothing is up.
dir="${LFD_SLURM_DIR:-/tmp/lfd-slurm}"
conf="$dir/slurm.conf"
cd /
if [ -e "$conf" ] && pgrep -f "slurmctld -f $conf" >/dev/null 2>&1; then
  export SLURM_CONF="$conf"
  scancel --user "$(id -un)" >/dev/null 2>&1 || true
  for _ in $(seq 1 40); do
    [ -z "$(squeue -h -o '%i' 2>/dev/null)" ] && break
    sleep 0.5
  done
fi
for daemon in slurmctld slurmd; do
  pkill -f "$daemon -f $conf" 2>/dev/null || true
done
for _ in $(seq 1 20); do
  pgrep -f "slurm(ctld|d) -f $conf" >/dev/null 2>&1 || break
  sleep 0.5
done
pkill -KILL -f "slurm(ctld|d) -f $conf" 2>/dev/null || true
if [ -e "$dir/run/munged.ours" ]; then
  pkill -x munged 2>/dev/null || true
  rm -f "$dir/run/munged.ours"
fi
exit 0
