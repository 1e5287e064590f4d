#!/usr/bin/env bash
# Compositor instructions per frame with and without cuts (callgrind, one thread): VolPack's
# example scene on its 2x volume, the inclusive count of `composite::composite` over 12
# frames of the turntable less that over 4, divided by 8: the steady state, after the first
# frames on each principal axis have found the rows a cut keeps. Repeatable where timings
# are not (scripts/clip-cost.sh times the same cuts).
#
# usage: scripts/clip-instructions.sh BINARY VOLDIR
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bin=$(readlink -f "$1") vols=$2
out=$(mktemp -d)
count() { # frames cut... -> inclusive instructions of composite::composite
  local frames=$1
  shift
  RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file="$out/cg" "$bin" render \
    --scene "$here/data/volpack-example.toml" --volume "$vols/brain-x2.raw" --dims 256,256,168 \
    --type u8 --size 512 --frames "$frames" --step-deg 5 "$@" --no-write >/dev/null 2>&1
  callgrind_annotate --inclusive=yes "$out/cg" 2>/dev/null |
    sed -n 's/^ *\([0-9,]*\) .*composite::composite \[.*/\1/p' | tr -d , | head -1
}
for cut in "" "--crop :,:,:" "--clip 1,0,0,0" "--clip 1,0.3,0.2,5" "--crop 64:192,64:192,42:126"; do
  # shellcheck disable=SC2086
  a=$(count 12 $cut)
  # shellcheck disable=SC2086
  b=$(count 4 $cut)
  echo "${cut:-none}: composite $(((a - b) / 8)) instructions per frame"
done
rm -rf "$out"
