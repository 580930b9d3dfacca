#!/usr/bin/env bash
# The name the results pages' recorded commands use for experiments/suite_gpu.sh with SECTION quality (its default):
# the same arguments, the same outputs.
SECTION=quality exec bash "$(dirname "$0")/suite_gpu.sh" "$@"
