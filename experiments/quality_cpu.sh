#!/usr/bin/env bash
# Issue 44's learning-quality runs on a CPU, in the order they are read, as one command that continues where the
# last one stopped: each step is an experiments/suite.py call, whose finished programs are skipped and stopped ones
# resumed from their latest checkpoint. Kill it at any time (SIGTERM: each run checkpoints at the end of its
# chunk); run it again to go on. Every run is 1 env per seed at replay ratio 1 (the published protocol): on a
# 2-core CPU the gradient updates, not the env steps, take most of a step's time, so more envs per seed would buy
# little and add a difference from the published runs.
#   1. TD3 at the TD3 paper's settings (preset td3-paper), 5 seeds, 100k steps, on halfcheetah and hopper: Brax's
#      robots on MJX, and Gymnasium's own envs (gym:HalfCheetah-v5, gym:Hopper-v5), read against the paper's curves.
#   2. The table: prioritised SPG (Table 7.5's preset), SPG, SPG+TD3 and TD3, 5 seeds, 100k steps, on ENVS.
#      It runs prioritised SPG and TD3 on every env first, the table's main comparison, then SPG and SPG+TD3.
#   3. Prioritised SPG against TD3 at 300k steps, 3 seeds, on the hopper of ENVS. Lent GPUs have run the pair at
#      16 envs per seed on hopper (curves to 300k) and walker2d (finished, final evaluations;
#      experiments/results/issue44-quality-mjx-gpu), so the CPU runs the one that lacks a final evaluation.
#   4. Prioritised SPG at the TD3 paper's optimiser settings (program per-spg-td3opt), 5 seeds, 100k, on ENVS:
#      a diagnostic of the table's SPG gap, after what the issue asks for.
# Every finished program's small files are kept in KEEP (default experiments/results/issue44-quality-mjx/runs, under
# version control; suite.py --keep), and a program finished there is skipped: checkpoints stay on the machine that
# wrote them, so a machine that is lent for less time than the stages take goes on where the last one's kept files
# end, program by program.
# Usage: bash experiments/quality_cpu.sh [OUT] [STAGES]    (OUT default results/issue44; STAGES default "1 2 3 4")
# ENVS (the table's four envs; default the Brax robots on MJX) may name gym: envs instead, e.g.
#   ENVS="gym:HalfCheetah-v5 gym:Hopper-v5 gym:Walker2d-v5 gym:Ant-v5" bash experiments/quality_cpu.sh
# Logs: OUT/logs/stage<N>.log. Report: python experiments/report.py OUT/quality (stage 3: OUT/300k/quality).
set -u
out=${1:-results/issue44}; stages=${2:-1 2 3 4}
envs=${ENVS:-halfcheetah hopper walker2d ant}
here=$(dirname "$0")
keep=${KEEP:-$here/results/issue44-quality-mjx/runs}
mkdir -p "$out/logs"
for stage in $stages; do
  case $stage in
    1) python "$here/suite.py" quality --out "$out" --keep "$keep" --programs td3-paper --steps 100000 --seeds 5 \
         --envs halfcheetah gym:HalfCheetah-v5 hopper gym:Hopper-v5 ;;
    2) python "$here/suite.py" quality --out "$out" --keep "$keep" --programs per-spg td3 --steps 100000 \
         --seeds 5 --envs $envs &&
       python "$here/suite.py" quality --out "$out" --keep "$keep" --programs spg spg-td3 --steps 100000 \
         --seeds 5 --envs $envs ;;
    3) long=$(for e in $envs; do case $e in *opper*) echo "$e";; esac; done)
       python "$here/suite.py" quality --out "$out/300k" --keep "$keep/300k" --programs per-spg td3 \
         --steps 300000 --seeds 3 --envs $long ;;
    4) python "$here/suite.py" quality --out "$out" --keep "$keep" --programs per-spg-td3opt --steps 100000 \
         --seeds 5 --envs $envs ;;
    *) echo "quality_cpu.sh: unknown stage $stage (valid: 1 2 3 4)" >&2; exit 2 ;;
  esac >> "$out/logs/stage$stage.log" 2>&1 || { echo "quality_cpu.sh: stage $stage stopped (exit $?); run again to go on" >&2; exit 1; }
done
