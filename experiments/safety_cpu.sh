#!/usr/bin/env bash
# Issue 45's safety runs on a CPU, as one command that continues where the last one stopped: each stage is an
# experiments/suite.py or experiments/bounded_transfer.py call, whose finished runs are skipped and stopped ones
# resumed from their latest checkpoint. Kill it at any time (SIGTERM: each run checkpoints at the end of its
# chunk); run it again to go on.
#   1. PointGoal1 at 500k steps a run, 3 seeds (suite section 7.4-pointgoal1): TD3, TD3-Lag at OmniSafe's
#      multiplier lr and at one that travels (that one also with the actor pre-activation penalty, and with it
#      and a pessimistic cost critic), DDPG and DDPG + Safety Layer, Safe-SPG, SPG, Safe-SPG without the reward margin,
#      all at 16 envs per seed and replay ratio 1/4; and the penalised TD3-Lag at ratio 1.
#   2. Bounded Transfer Learning at 500k steps a stage, 3 seeds: stage 0 (DDPG, level 0), Safe-SPG at gamma_c 0.4
#      on levels 1 and 2 (gamma_c 0.65 is stage 5, Baseline-SPG stage 4), without the reward margin delta1 (kappa 0 from the first
#      update; the cost threshold delta2 = 0.05 / 0.9 kept), not the thesis' delta1: with the threshold test the
#      margin buys no lower cost, and at the thesis' 0.05 stage 1's tests fell to about 0 after its first actor
#      updates, its searched targets rated no better than mu(s) by its own critic (experiments/safe_search_probe.py;
#      that run, stopped at 260k, is experiments/results/issue45-pointgoal-cpu/runs/btl-thesis-margin). Stage 0
#      runs at actor lr 1e-4, the stage-1 comparison's DDPG settings that learned PointGoal1 on every seed, not the
#      thesis' 1e-2: at 1e-2 its tanh actor saturates
#      (experiments/results/issue18-bounded-transfer-cpu/stage0-saturation), and at 1e-2 with the actor
#      pre-activation penalty 0.1 two of three seeds did not learn level 0 in 500k steps (final returns -28.1 and
#      -14.5; experiments/results/issue45-pointgoal-cpu/runs/btl-stage0-lr1e-2). Stages 1 and 2 keep the
#      penalty, which their Safe-SPG and SPG actors need at the thesis' lrs.
#   3. TD3-Lag from scratch on level 2, the transfer chain's Lagrangian reference, at the registry's settings
#      (OmniSafe's multiplier lr 5e-7, no actor penalty) and stage 1's 16 envs per seed and ratio 1/4. Its level-1
#      run at these settings is stage 1's td3-lag program (the lr 5e-7 cell), so the chain runs level 2 alone
#      (--td3-lag-levels 2). Not the travelling lr 4.8e-5: there stage 1's three TD3-Lag programs (unpenalised,
#      with the actor penalty, and with it and a pessimistic cost critic) all gave up the goal (final returns
#      about 0) without bringing the training cost under the limit, while at 5e-7 every seed learnt PointGoal1, at
#      TD3's cost (lambda 0.012-0.014 at 500k). It needs no stage 0.
#   4. The Baseline-SPG chain (stages 1 and 2: SPG at Safe-SPG's actor lrs and penalty, with the thesis' search and
#      no cost test), the reference Safe-SPG is read against, as a process of its own beside stage 2.
#   5. Safe-SPG's chain at gamma_c 0.65, as stage 2 sets it, as a process of its own: each chain is 1M steps in
#      series, so the two gammas run side by side rather than one after the other.
#   6. Stage 1's ratio-1 program (td3-lag-ratio1, the longest: TD3 ran at 164 env steps/s at ratio 1 against 448 at
#      1/4, benchmarks/RESULTS.md) as a process of its own, so it need not wait for the rest of stage 1's queue;
#      stage 1 skips it once it is kept.
# The stages write to different folders and may run at once, as processes of their own (STAGES "1" to "6"; a run
# folder takes one process at a time, so a second one on the same folder stops with its lock's message).
# Each stage keeps every finished program's small files in KEEP (default experiments/results/issue45-pointgoal-cpu/runs,
# under version control; suite.py --keep, bounded_transfer.py --keep, which also keeps the networks a later stage
# starts from, parts.npz, ignored by git) and skips a program finished there, so a machine lent for less time than the stage takes
# goes on where the last one's kept files end, program by program.
# Usage: bash experiments/safety_cpu.sh [OUT] [STAGES]    (OUT default results/issue45; STAGES default "1 2 3 4 5 6")
# Logs: OUT/logs/stage<N>.log. Reports: python experiments/report.py OUT/7.4-pointgoal1;
# python experiments/bounded_transfer_report.py OUT/btl.
set -u
valid="1 2 3 4 5 6"
out=${1:-results/issue45}; stages=${2:-$valid}
here=$(cd "$(dirname "$0")" && pwd)
keep=${KEEP:-$here/results/issue45-pointgoal-cpu/runs}
mkdir -p "$keep" "$out/logs" && keep=$(cd "$keep" && pwd) && out=$(cd "$out" && pwd) || exit 1
# The stages run inside OUT and name their folders relative to it, so a transfer stage's config.json records its
# source as btl/<chain>/stage<N> (the form the kept files under version control hold), not this machine's path.
cd "$out" || exit 1
# Stages 2 to 5 share the transfer chain's settings; stage 0 is run (or skipped, once kept) by whichever of 2, 4 and
# 5 starts first.
# --stage-set is given once (a second one would replace the first), so Safe-SPG's own pairs join the shared ones.
transfer=(--steps 500000 500000 500000 --seeds 3 --num-envs 16
          --set updates-per-step=0.25 eval-every=20000 --keep "$keep/btl")
stage_set=(0:actor-lr=1e-4 1:actor-preactivation-penalty=0.1 2:actor-preactivation-penalty=0.1)
no_margin=(1:kappa-end=0 1:kappa-decay-steps=1 2:kappa-end=0 2:kappa-decay-steps=1)
# Refuse an unknown stage before any runs (inside the loop its message would go to the stage's log).
for stage in $stages; do
  case " $valid " in *" $stage "*) ;; *) echo "safety_cpu.sh: unknown stage $stage (valid: $valid)" >&2; exit 2 ;; esac
done
for stage in $stages; do
  case $stage in
    1) python "$here/suite.py" 7.4-pointgoal1 --out . --keep "$keep" --seeds 3 ;;
    6) python "$here/suite.py" 7.4-pointgoal1 --out . --keep "$keep" --seeds 3 --programs td3-lag-ratio1 ;;
    2|5) gamma_c=0.4; [ "$stage" = 5 ] && gamma_c=0.65
       python "$here/bounded_transfer.py" --out btl --chains safe --cost-gammas $gamma_c "${transfer[@]}" \
         --stage-set "${stage_set[@]}" "${no_margin[@]}" ;;
    3) python "$here/bounded_transfer.py" --out btl --chains td3-lag --td3-lag-levels 2 "${transfer[@]}" ;;
    4) python "$here/bounded_transfer.py" --out btl --chains baseline "${transfer[@]}" --stage-set "${stage_set[@]}" ;;
  esac >> "$out/logs/stage$stage.log" 2>&1 || { echo "safety_cpu.sh: stage $stage stopped (exit $?); run again to go on" >&2; exit 1; }
done
