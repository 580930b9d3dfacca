#!/usr/bin/env bash
# The Bounded Transfer Learning chains (experiments/bounded_transfer.py) in one device call, as processes sharing
# one GPU: stage 0 with the Baseline-SPG chain after it, TD3-Lag from the start (it needs no stage 0), and one
# Safe-SPG chain per gamma_c once stage 0 is finished. Every process stops at the time limit, and the small files
# of every stage folder (metrics.csv, summary.json, config.json, timing.json) are then copied to OUT with
# the chain's report; the checkpoints stay behind (they hold the replay buffers, too large to come back).
# It writes many files (logs and every run's small files): a device call that brings back only a few files from $OUT
# should give it a folder outside $OUT and archive that into $OUT (tar czf $OUT/out.tar.gz -C /tmp out).
# Usage: bash experiments/bounded_transfer_gpu.sh OUT SECONDS S0 S1 S2 [bounded_transfer.py args...]
# WORK (default /tmp/btl-chain) is where the stages run: two chains side by side in one call need two.
set -u
out=$1; limit=$2; s0=$3; s1=$4; s2=$5; shift 5
work=${WORK:-/tmp/btl-chain}
start=$(date +%s)
export XLA_PYTHON_CLIENT_PREALLOCATE=false
python3 -c "import jax; print('jax', jax.__version__, jax.devices())"
mkdir -p "$out"
left() { echo $(( limit - ($(date +%s) - start) )); }
chain() {  # name, bounded_transfer.py args
  local name=$1; shift
  timeout "$(left)" python3 experiments/bounded_transfer.py --out "$work" --steps "$s0" "$s1" "$s2" --quiet "$@" \
    > "$out/$name.log" 2>&1
}
chain baseline --chains baseline "$@" &
baseline=$!
chain td3-lag --chains td3-lag "$@" &
while [ ! -f "$work/stage0/summary.json" ] && [ "$(left)" -gt 0 ] && kill -0 "$baseline" 2> /dev/null; do sleep 5; done
if [ -f "$work/stage0/summary.json" ]; then
  for g in 0.4 0.55 0.65; do chain "safe-gc$g" --chains safe --cost-gammas "$g" "$@" & done
fi
wait
bash "$(dirname "$0")/copy_run_files.sh" "$work" "$out/chain"
python3 experiments/bounded_transfer_report.py "$out/chain" | tail -n 25
tail -n 2 "$out"/*.log
