#!/usr/bin/env bash
# What a cut costs: one shearwarp binary on VolPack's example scene at 2x (and 4x when
# VOLDIR holds brain-x4.raw), interleaved rounds of: no cut; a crop of everything (the cut
# loop's own cost, every voxel kept); a clip plane through the middle (half the voxels);
# a crop to the middle eighth. Prints the median frame time of each.
#
# usage: scripts/clip-cost.sh BINARY VOLDIR [ROUNDS]
#   VOLDIR holds brain-x2.raw (and brain-x4.raw) as ../shared/bench/volpack/run.sh writes them.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bin=$1 vols=$2 rounds=${3:-5}
scene=$here/data/volpack-example.toml
cuts=("none" "--crop :,:,:" "--clip 1,0,0,0" "--crop 64:192,64:192,42:126")
for s in 2 4; do
  case $s in
    2) vol=(--volume "$vols/brain-x2.raw" --dims 256,256,168 --type u8 --size 512 --frames 36) ;;
    4) vol=(--volume "$vols/brain-x4.raw" --dims 512,512,336 --type u8 --size 1024 --frames 12)
       [ -f "$vols/brain-x4.raw" ] || continue ;;
  esac
  out=$(mktemp -d)
  for r in $(seq 1 "$rounds"); do
    for c in "${!cuts[@]}"; do
      cut=${cuts[$c]}
      [ $s = 4 ] && cut=${cut//64:192,64:192,42:126/128:384,128:384,84:252}
      [ "$cut" = none ] && cut=""
      # shellcheck disable=SC2086
      "$bin" render --scene "$scene" "${vol[@]}" --step-deg 5 $cut --timing --no-write \
        2>/dev/null | sed -n 's/.*ms_per_frame median \([0-9.]*\).*/\1/p' >> "$out/$c"
    done
  done
  med() { sort -g | awk '{v[NR]=$1} END {print v[int((NR+1)/2)]}'; }
  echo "== x$s"
  for c in "${!cuts[@]}"; do
    echo "${cuts[$c]}: ms_per_frame median $(med < "$out/$c")"
  done
  rm -rf "$out"
done
