#!/usr/bin/env bash
# Groups of experiments/safety_pointgoal1.py in one device call, as processes sharing one GPU, each stopping
# after the last chunk that leaves time for its final evaluation.
# It writes many files (logs and every run's small files): a device call that brings back only a few files from $OUT
# should give it a folder outside $OUT and archive that into $OUT (tar czf $OUT/out.tar.gz -C /tmp out).
# Usage: bash experiments/safety_pointgoal1_gpu.sh OUT_DIR [SECONDS] [GROUPS] [extra args...]
# GROUPS: a quoted list, default "lag sl ddpg" (issue 17's comparison); "ablation" is the nine Safe-SPG groups.
# The groups are latency-bound at 80 envs x 9 members (one PointGoal1 step is several ms on a GPU whatever the
# batch), so running them side by side costs far less than running them one after another.
set -u
out=$1; limit=${2:-540}; groups=${3:-lag sl ddpg}; shift; shift || true; shift || true
if [ "$groups" = ablation ]; then
  groups=$(for t in relative threshold literal; do for o in dpg spg spgr; do echo -n "safe-$t-$o "; done; done)
fi
export XLA_PYTHON_CLIENT_PREALLOCATE=false
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
for group in $groups; do
  python3 experiments/safety_pointgoal1.py --group "$group" --out "$out/runs" --time-limit "$limit" "$@" \
    > "$out/$group.log" 2>&1 &
done
wait
tail -n 3 "$out"/*.log
