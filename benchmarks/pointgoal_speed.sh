#!/usr/bin/env bash
# Issue 16's PointGoal figures, in two device calls of under 10 minutes: env steps/s and per-step latency of
# the default model beside the faithful one (MuJoCo's solver budget, every vase simulated: the model before
# issue 16) and a smaller solver budget, then TD3 training throughput on pointgoal1 and pointgoal2 (8 seeds x
# 16 envs); a third call (training2) times TD3 on each level in a program of its own (pointgoal2 did not fit
# the training call's time limit beside pointgoal1). Every file is written row by row, so a run cut short keeps what it measured; each row compiles
# its own rollout (tens of seconds on a GPU), so the rows are few and the most wanted come first.
#
#   bash benchmarks/pointgoal_speed.sh OUTDIR envs|training|training2 [python]
set -uo pipefail
out=${1:?usage: pointgoal_speed.sh OUTDIR envs|training|training2 [python]}
part=${2:?usage: pointgoal_speed.sh OUTDIR envs|training|training2 [python]}
py=${3:-python3}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
faithful='faithful={"solver_iterations": 100, "solver_ls_iterations": 50, "vase_slots": 0}'
it1='it1={"solver_iterations": 1, "solver_ls_iterations": 4}'
envs=("$here/pointgoal_envs.py" --env-steps 400000 --max-scan 100 --min-seconds 1)
case "$part" in
  envs)
    timeout 200 "$py" "${envs[@]}" --levels 1 2 --num-envs 16384 1 16 --out "$out/gpu_pointgoal_default.json"
    timeout 60 "$py" "${envs[@]}" --levels 0 --num-envs 16384 1 --out "$out/gpu_pointgoal_default_level0.json"
    timeout 120 "$py" "${envs[@]}" --levels 1 2 --num-envs 16384 1 --model "$it1" --out "$out/gpu_pointgoal_it1.json"
    timeout 150 "$py" "${envs[@]}" --levels 1 2 --num-envs 1 2048 --model "$faithful" \
      --out "$out/gpu_pointgoal_faithful.json" ;;
  training)
    timeout 290 "$py" "$here/train_throughput.py" --algos td3 --envs pointgoal1 pointgoal2 --seeds 8 \
      --num-envs 16 --updates-per-step 0.0625 --chunks 2 --eval-every 5000 --out "$out/gpu_pointgoal_training.json"
    timeout 150 "$py" "${envs[@]}" --levels 2 --num-envs 1 16 --out "$out/gpu_pointgoal_default_level2.json"
    timeout 120 "$py" "${envs[@]}" --levels 2 --num-envs 16384 1 --model "$it1" --out "$out/gpu_pointgoal_it1_level2.json" ;;
  training2)
    for level in 1 2; do
      timeout $((level == 1 ? 200 : 360)) "$py" "$here/train_throughput.py" --algos td3 --envs pointgoal$level \
        --seeds 8 --num-envs 16 --updates-per-step 0.0625 --chunks 2 --eval-every 5000 \
        --out "$out/gpu_throughput_pointgoal${level}.json"
    done ;;
  *) echo "pointgoal_speed.sh: error: part must be envs, training or training2, got '$part'" >&2; exit 2 ;;
esac
