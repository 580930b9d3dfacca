#!/usr/bin/env bash
# Issue 19's learning-quality table (experiments/suite.py quality) in one device call: one process per env and
# program, all sharing one GPU (each program is launch-bound at 5 seeds x 16 envs, so side by side they cost far
# less than one after another). Every process stops at the time limit; the small files of every run folder
# (metrics.csv, summary.json, config.json, timing.json) are then copied to OUT/quality with the report; the
# checkpoints stay behind (they hold the replay buffers, too large to come back).
# That is a log per program and four files per run folder: a device call that brings back only a few files from $OUT
# should give this script a folder outside $OUT and archive it there (tar czf $OUT/q.tar.gz -C /tmp qout).
# Usage: bash experiments/quality_gpu.sh OUT SECONDS STEPS "ENVS" ["PROGRAMS"] [suite.py --set pairs...]
# With ENVS1=1 in the environment, TD3 and SPG on halfcheetah also run at 1 env per seed (OUT/envs1): the check
# that 16 envs per seed at replay ratio 1 does not change the learning problem.
set -u
out=$1; limit=$2; steps=$3; envs=$4; progs=${5:-spg per-spg spgr-td3 spg-td3 td3 ddpg}; shift 5 || shift $#
work=/tmp/quality
start=$(date +%s)
export XLA_PYTHON_CLIENT_PREALLOCATE=false
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
mkdir -p "$out"
left() { echo $(( limit - ($(date +%s) - start) )); }
for env in $envs; do
  for prog in $progs; do
    timeout "$(left)" python3 experiments/suite.py quality --out "$work" --envs "$env" --programs "$prog" \
      --steps "$steps" --quiet --set num-envs=16 "$@" > "$out/$env-$prog.log" 2>&1 &
  done
done
if [ "${ENVS1:-0}" = 1 ]; then
  for prog in td3 spg; do
    timeout "$(left)" python3 experiments/suite.py quality --out "$work-envs1" --envs halfcheetah --programs "$prog" \
      --steps "$steps" --quiet --set num-envs=1 "$@" > "$out/envs1-$prog.log" 2>&1 &
  done
fi
wait
for dir in "$work" "$work-envs1"; do
  [ -d "$dir" ] || continue
  dest="$out/$(basename "$dir")"
  bash "$(dirname "$0")/copy_run_files.sh" "$dir" "$dest"
  python3 experiments/report.py "$dest" --at-step max-common | tail -n 40
done
tail -n 2 "$out"/*.log
