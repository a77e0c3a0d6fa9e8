#!/usr/bin/env bash
# The Slurm tests: a one-node cluster (up.sh), then
#   1. a sweep of 8 variants and a PSO of 4 particles x 3 iterations through Slurm give lock files identical to a
#      local run's;
#   2. a job cancelled with `scancel` mid-run fails the run, and a rerun completes with the same lock file;
#   3. a failing job is reported with its stage, job id and log; a request beyond the cluster is refused;
#   4. Ctrl-C (SIGINT) to the driver cancels the jobs it submitted.
# Needs root (it starts the cluster); elsewhere it says so and skips (exit 0). `LFD=path` picks the binary
# (default: a release build made here).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
# With LFD_REQUIRE_SLURM=1 (CI as root) a cluster that cannot start is a failure, not a skip.
skip() {
  if [ -n "${LFD_REQUIRE_SLURM:-}" ]; then
    echo "tests/slurm: FAILED: $* (LFD_REQUIRE_SLURM is set)" >&2
    exit 1
  fi
  echo "tests/slurm: skipped: $*" >&2
  exit 0
}
[ "$(id -u)" -eq 0 ] || skip "starting a Slurm cluster needs root"
set +e
conf="$("$here/up.sh" </dev/null)"
up=$?
set -e
if [ $up -eq 3 ]; then
  skip "Slurm cannot be installed or started here"
elif [ $up -ne 0 ]; then
  # A machine whose host name Slurm cannot use, or without what slurmd needs: its logs say which.
  tail -n 5 "${LFD_SLURM_DIR:-/tmp/lfd-slurm}"/log/*.log >&2 || true
  "$here/down.sh"
  skip "the one-node cluster did not start (exit $up)"
fi
eval "$conf"
if [ -z "${LFD:-}" ]; then
  (cd "$repo" && cargo build --release --quiet)
  LFD="$repo/target/release/lfd"
fi
work="$(mktemp -d)"
# The cluster is this test's own: whatever is left of its jobs goes with it, and so do its daemons (unless
# LFD_SLURM_KEEP is set, which keeps both the cluster and the work folder for a look).
trap 'cd /; scancel --user "$(id -un)" >/dev/null 2>&1 || true; [ -n "${LFD_SLURM_KEEP:-}" ] || { rm -rf "$work"; "$here/down.sh"; }' EXIT
proj="$work/project"
mkdir -p "$proj/data" "$proj/bad"
touch "$proj/lfd.toml"
cp "$here"/project/*.yaml "$proj/"
cp -r "$repo/experiments/data/mouse-3" "$repo/experiments/data/rollover" "$proj/data/"
cp -r "$repo/experiments/robots" "$proj/"
printf 't,x,y\n0,0.1,0.2\n0.01,NaN,0.2\n0.02,0.1,0.2\n' >"$proj/bad/demo-01.csv"
fail() { echo "tests/slurm: FAILED: $*" >&2; exit 1; }
pass() { echo "tests/slurm: ok: $*" >&2; }
cd "$proj"

# 1. Local and Slurm runs agree, lock file for lock file.
for exp in sweep-8 pso-4x3; do
  "$LFD" run "$exp.yaml" --artifacts "$work/local-$exp" -j 2 >"$work/local-$exp.log" 2>&1 || { cat "$work/local-$exp.log"; fail "local run of $exp"; }
  mv "$exp.lock" "$work/$exp.local.lock"
  start=$(date +%s%N)
  "$LFD" run "$exp.yaml" --artifacts "$work/slurm-$exp" --executor slurm >"$work/slurm-$exp.log" 2>&1 || { cat "$work/slurm-$exp.log"; fail "Slurm run of $exp"; }
  end=$(date +%s%N)
  cmp "$exp.lock" "$work/$exp.local.lock" || { diff "$exp.lock" "$work/$exp.local.lock" | head -20; fail "$exp: the Slurm run's lock file differs from the local one"; }
  grep -q "^slurm: " "$work/slurm-$exp.log" || fail "$exp: the Slurm run submitted no job"
  pass "$exp through Slurm: lock file identical to the local run's ($(grep '^slurm: ' "$work/slurm-$exp.log" | sed 's/;.*logs.*//'); wall $(( (end - start) / 1000000 )) ms)"
  rm "$exp.lock"
done
grep -q "request(s)" "$work"/slurm-pso-4x3/runs/slurm-pso-4x3/slurm/*/array-*.sh || fail "the PSO's candidates did not run as job arrays"
arrays=$(grep -l "request(s)" "$work"/slurm-pso-4x3/runs/slurm-pso-4x3/slurm/*/array-*.sh | wc -l)
[ "$arrays" -eq 3 ] || fail "the PSO submitted $arrays candidate arrays, not one per iteration (3)"
pass "the PSO ran its 3 iterations as 3 job arrays of candidates"

# 2. scancel mid-run, then a correct rerun on the same cache.
"$LFD" run slow.yaml --allow-commands --artifacts "$work/local-slow" -j 2 >"$work/local-slow.log" 2>&1 || { cat "$work/local-slow.log"; fail "local run of slow"; }
mv slow.lock "$work/slow.local.lock"
"$LFD" run slow.yaml --allow-commands --artifacts "$work/cancel" --executor slurm >"$work/cancel.log" 2>&1 &
driver=$!
victim=""
for _ in $(seq 1 240); do
  victim="$(squeue -h -o '%i %t %j' 2>/dev/null | awk '$2 == "R" && $3 ~ /^lfd-/ {print $1; exit}' || true)"
  [ -n "$victim" ] && break
  sleep 0.25
done
[ -n "$victim" ] || { kill "$driver" 2>/dev/null; fail "no job of the run started"; }
scancel "$victim"
set +e
wait "$driver"
code=$?
set -e
[ $code -ne 0 ] || { cat "$work/cancel.log"; fail "the run whose job $victim was cancelled exited 0"; }
grep -q "job $victim" "$work/cancel.log" || { cat "$work/cancel.log"; fail "the cancelled job is not reported"; }
[ ! -e slow.lock ] || fail "the cancelled run wrote a lock file"
"$LFD" run slow.yaml --allow-commands --artifacts "$work/cancel" --executor slurm >"$work/rerun.log" 2>&1 || { cat "$work/rerun.log"; fail "the rerun after scancel"; }
cmp slow.lock "$work/slow.local.lock" || fail "the rerun after scancel gave another lock file"
rm slow.lock
pass "job $victim cancelled mid-run (exit $code); the rerun completed with the local lock file"

# 3. A failing job names its stage, job and log.
set +e
"$LFD" run failing.yaml --artifacts "$work/failing" --executor slurm >"$work/failing.log" 2>&1
code=$?
set -e
[ $code -eq 2 ] || { cat "$work/failing.log"; fail "a stage failing on a demo with a NaN exited $code, not 2 (an input to fix)"; }
grep -q "stage \`demos\` failed" "$work/failing.log" || { cat "$work/failing.log"; fail "the failure does not name the stage"; }
grep -q "Slurm job [0-9]*_0, log .*\.log" "$work/failing.log" || { cat "$work/failing.log"; fail "the failure does not name the job and its log"; }
pass "a failing job is reported: $(grep "stage \`demos\` failed" "$work/failing.log" | head -c 160)"

# 3b. A request the cluster cannot meet is refused (by sbatch, or left pending for a reason that never clears),
# with the stage named, instead of waited on forever.
set +e
"$LFD" run too-big.yaml --artifacts "$work/too-big" --executor slurm >"$work/too-big.log" 2>&1
code=$?
set -e
[ $code -eq 2 ] || { cat "$work/too-big.log"; fail "a job Slurm refuses exited $code, not 2"; }
grep -qE "stage \`demos\` failed: (sbatch refused the job|Slurm will not start job)" "$work/too-big.log" || { cat "$work/too-big.log"; fail "the refusal does not name the stage"; }
pass "a request beyond the cluster is refused: $(grep -E 'sbatch refused|will not start' "$work/too-big.log" | head -c 160)"

# 4. Ctrl-C to the driver cancels what it submitted.
"$LFD" run slow.yaml --allow-commands --artifacts "$work/interrupt" --executor slurm >"$work/interrupt.log" 2>&1 &
driver=$!
name=""
for _ in $(seq 1 240); do
  name="$(squeue -h -o '%j %t' 2>/dev/null | awk '$1 ~ /^lfd-/ && $2 == "R" {print $1; exit}' || true)"
  [ -n "$name" ] && break
  sleep 0.25
done
[ -n "$name" ] || { kill "$driver" 2>/dev/null; fail "no job of the interrupted run was submitted"; }
kill -INT "$driver"
set +e
wait "$driver"
code=$?
set -e
[ $code -eq 130 ] || { cat "$work/interrupt.log"; fail "the interrupted driver exited $code, not 130"; }
left="x"
for _ in $(seq 1 40); do
  left="$(squeue -h -n "$name" -o '%i %t' 2>/dev/null | grep -v ' CG$' || true)"
  [ -z "$left" ] && break
  sleep 0.25
done
[ -z "$left" ] || fail "jobs of the interrupted run are still queued or running: $left"
pass "Ctrl-C cancelled the run's jobs (exit 130, none left in the queue within 10 s)"
echo "tests/slurm: all passed" >&2
