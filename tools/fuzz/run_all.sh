#!/usr/bin/env bash
# Fuzzes every target for SECONDS each (default 600), then minimises its
# corpus; a crash's input lands in tools/fuzz/artifacts/<target>/. Log lines
# "<target> <seconds> <exit code> <execs>" go to tools/fuzz/last_run.txt.
# Usage (repository root): tools/fuzz/run_all.sh [SECONDS] [TARGET...]
set -uo pipefail
cd "$(dirname "$0")/../.."
SECONDS_EACH="${1:-600}"
shift || true
TARGETS=("$@")
if [ ${#TARGETS[@]} -eq 0 ]; then
  TARGETS=(safetensors splat_ply npy colmap colmap_binary points_ply trajectory transforms queries calibration kitti_calibration depth_config tum_file_list kitti_times stage_cache checkpoint depth_png view_script sift_observations)
fi
: > tools/fuzz/last_run.txt
for t in "${TARGETS[@]}"; do
  mkdir -p "tools/fuzz/artifacts/$t"
  start=$(date +%s)
  cargo +nightly fuzz run "$t" --fuzz-dir tools/fuzz -O -- \
    -max_total_time="$SECONDS_EACH" -max_len=65536 -rss_limit_mb=4096 \
    -artifact_prefix="tools/fuzz/artifacts/$t/" > "tools/fuzz/artifacts/$t/log.txt" 2>&1
  code=$?
  execs=$(grep -o "Done [0-9]* runs" "tools/fuzz/artifacts/$t/log.txt" | grep -o "[0-9]*" | tail -1)
  echo "$t $(( $(date +%s) - start )) $code ${execs:-?}" >> tools/fuzz/last_run.txt
  cargo +nightly fuzz cmin "$t" --fuzz-dir tools/fuzz -O > /dev/null 2>&1 || true
done
