#!/usr/bin/env bash
# Issue 16's PointGoal figures, in two device calls of under 10 minutes: env steps/s and per-step latency of
# the default model beside the faithful one (MuJoCo's solver budget, every vase simulated: the model before
# issue 16) and a smaller solver budget, then TD3 training throughput on pointgoal1 and pointgoal2 (8 seeds x
# 16 envs); a third call (levers) times TD3 on pointgoal2 alone, then the default model beside elliptic friction
# cones on the same card. Every file is written row by row, so a run cut short keeps what it measured; each row compiles
# its own rollout (tens of seconds on a GPU), so the rows are few and the most wanted come first.
#
#   bash benchmarks/pointgoal_speed.sh OUTDIR envs|training|levers [python]
set -uo pipefail
out=${1:?usage: pointgoal_speed.sh OUTDIR envs|training|levers [python]}
part=${2:?usage: pointgoal_speed.sh OUTDIR envs|training|levers [python]}
py=${3:-python3}
here=$(cd "$(dirname "$0")" && pwd)
mkdir -p "$out"
faithful='faithful={"solver_iterations": 100, "solver_ls_iterations": 50, "vase_slots": 0}'
elliptic='elliptic={"cone": "elliptic"}'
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
  levers)
    timeout 330 "$py" "$here/train_throughput.py" --algos td3 --envs pointgoal2 --seeds 8 \
      --num-envs 16 --updates-per-step 0.0625 --chunks 2 --eval-every 5000 --out "$out/gpu_pointgoal2_training.json"
    timeout 130 "$py" "${envs[@]}" --levels 1 2 --num-envs 16384 1 --out "$out/gpu_pointgoal_levers_default.json"
    timeout 130 "$py" "${envs[@]}" --levels 1 2 --num-envs 16384 1 --model "$elliptic" \
      --out "$out/gpu_pointgoal_elliptic.json" ;;
  *) echo "pointgoal_speed.sh: error: part must be envs, training or levers, got '$part'" >&2; exit 2 ;;
esac
