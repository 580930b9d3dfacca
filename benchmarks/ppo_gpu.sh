#!/usr/bin/env bash
# Issue 20's throughput table on the GPU in one device call: spgjax PPO beside Brax's PPO (benchmarks/ppo_throughput.py)
# at the points that matter most first, each point its own JSON (row by row), all under one time limit, so a call cut
# short keeps every point it finished. Epochs of 8 updates: Brax's training/sps includes a fixed cost per epoch,
# which made its CPU figure at 256 envs 2,947 steps/s with epochs of 2 updates and 4,176 with 4.
# Usage: bash benchmarks/ppo_gpu.sh OUT SECONDS
set -u
out=$1; limit=$2
start=$(date +%s)
left() { echo $(( limit - ($(date +%s) - start) )); }
mkdir -p "$out"
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
# POINTS (optional, "env num_envs;env num_envs;..."): other points, e.g. a small one to check the script on a CPU.
IFS=';' read -r -a points <<< "${POINTS:-halfcheetah 4096;halfcheetah 16384;ant 4096;pointgoal1 4096;halfcheetah 1024;ant 16384;pointgoal1 16384;halfcheetah 256}"
for point in "${points[@]}"; do
  set -- $point
  [ "$(left)" -gt 30 ] || break
  timeout "$(left)" python3 benchmarks/ppo_throughput.py --envs "$1" --num-envs "$2" --updates 8 --repeats 3 \
    --out "$out/gpu_ppo_$1_$2.json" 2>&1 | grep -E "^(spgjax|brax) " | tee -a "$out/gpu_ppo.log"
done
