#!/usr/bin/env bash
# Copy the small files of every run folder under SRC (metrics.csv, summary.json, config.json, timing.json) to the
# same places under DEST, leaving the checkpoints behind (they hold replay buffers, too large to come back from a
# device call). Usage: bash experiments/copy_run_files.sh SRC DEST
set -u
src=$1; dest=$2
(cd "$src" && find . \( -name metrics.csv -o -name summary.json -o -name config.json -o -name timing.json \) \
  -not -path "*/checkpoints/*") | while read -r f; do mkdir -p "$dest/$(dirname "$f")"; cp "$src/$f" "$dest/$f"; done
