#!/usr/bin/env bash
# The PointGoal1 safety comparison in one device call: the three groups of experiments/safety_pointgoal1.py
# (lag, sl, ddpg) as three processes sharing one GPU, each stopping after the last chunk that leaves time for
# its final evaluation. Usage: bash experiments/safety_pointgoal1_gpu.sh OUT_DIR [SECONDS] [extra args...]
# The groups are latency-bound at 80 envs x 9 members (one PointGoal1 step is several ms on a GPU whatever the
# batch), so running them side by side costs far less than running them one after another.
set -u
out=$1; limit=${2:-540}; shift; shift || true
export XLA_PYTHON_CLIENT_PREALLOCATE=false
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
for group in lag sl ddpg; do
  python3 experiments/safety_pointgoal1.py --group "$group" --out "$out/runs" --time-limit "$limit" "$@" \
    > "$out/$group.log" 2>&1 &
done
wait
tail -n 3 "$out"/*.log
