#!/usr/bin/env bash
# Two shearwarp binaries on VolPack's example scene at 1x, 2x and 4x (the turntables of
# scripts/volpack-compare.sh), interleaved, on two threads and on one: the median frame time
# and preprocessing of each, so that a change can be shown not to slow the classic path.
#
# usage: scripts/ab-volpack-scene.sh BINARY_A BINARY_B VOLDIR [ROUNDS]
#   VOLDIR holds brain-x2.raw and brain-x4.raw (../shared/bench/volpack/run.sh VOLDIR).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
a=$1 b=$2 vols=$3 rounds=${4:-5}
scene=$here/data/volpack-example.toml
for s in 1 2 4; do
  case $s in
    1) args=(--frames 72) ;;
    2) args=(--volume "$vols/brain-x2.raw" --dims 256,256,168 --type u8 --size 512 --frames 36) ;;
    4) args=(--volume "$vols/brain-x4.raw" --dims 512,512,336 --type u8 --size 1024 --frames 12) ;;
  esac
  for t in 2 1; do
    echo "== x$s, $t thread(s)"
    RAYON_NUM_THREADS=$t "$here/scripts/ab.sh" "$a" "$b" "$rounds" --scene "$scene" "${args[@]}" \
      --step-deg 5 | grep '^median'
  done
done
