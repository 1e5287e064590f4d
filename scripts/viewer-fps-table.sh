#!/usr/bin/env bash
# The viewer's frame rate while turning (scripts/viewer-fps.sh), three rounds each, at 512 and
# 1024 windows: VolPack's scene on brainsmall (the built-in demo) and on its 4x copy, and the
# CT head with the defaults.
#
# usage: scripts/viewer-fps-table.sh VOLPACK_BENCH_DIR VOLUMES_DIR
#   VOLPACK_BENCH_DIR: where ../shared/bench/volpack/run.sh wrote brain-x4.raw
#   VOLUMES_DIR: where ../shared/data/get-volumes.sh put ct_head.nhdr
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
vp=$1
vols=$2
fps=$here/scripts/viewer-fps.sh
run() { # label size args...
  local label=$1 size=$2
  shift 2
  for r in 1 2 3; do
    echo "$label round $r $("$fps" "$size" "$@" | tail -1)"
  done
}
for size in 512 1024; do
  run "brainsmall" "$size"
  run "brainsmall-x4" "$size" --scene "$here/data/volpack-example.toml" \
    --volume "$vp/brain-x4.raw" --dims 512,512,336 --type u8
  run "ct-head" "$size" "$vols/ct_head.nhdr"
done
