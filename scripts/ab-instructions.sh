#!/usr/bin/env bash
# Instructions per frame of two builds over a set of render options (callgrind, one thread):
# VolPack's example scene at 512², (11 frames − 1 frame)/10 of a still view (`--step-deg 0`),
# so that preprocessing cancels. Repeatable where timings are not.
#
# usage: scripts/ab-instructions.sh BINARY_A BINARY_B [OPTIONS ...]
#   each OPTIONS argument is one set, e.g. "--slice-samples 2" (default: a set covering
#   the compositor's paths)
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
a=$(readlink -f "$1") b=$(readlink -f "$2")
shift 2
sets=("$@")
[ ${#sets[@]} -gt 0 ] || sets=("" "--supersample 2" "--slice-samples 2" "--interp nearest"
  "--crop 10:100,:,20:" "--clip 1,0.5,0,-5 --slice-samples 2" "--shadows --light -0.5,-0.3,1"
  "--perspective 30" "--mode mip" "--preintegrated" "--max-opacity 1")
count() { # binary frames options -> instructions
  local bin=$1 frames=$2
  shift 2
  # shellcheck disable=SC2068
  RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null "$bin" render \
    --scene "$here/data/volpack-example.toml" --size 512 --frames "$frames" --step-deg 0 $@ \
    --no-write 2>&1 >/dev/null | sed -n 's/.*Collected : *\([0-9]*\).*/\1/p'
}
printf '%-40s %12s %12s %8s\n' options A B B/A
for s in "${sets[@]}"; do
  # shellcheck disable=SC2086
  ia=$(( ($(count "$a" 11 $s) - $(count "$a" 1 $s)) / 10 ))
  # shellcheck disable=SC2086
  ib=$(( ($(count "$b" 11 $s) - $(count "$b" 1 $s)) / 10 ))
  printf '%-40s %12d %12d %8.4f\n' "${s:-(classic)}" "$ia" "$ib" "$(echo "$ib / $ia" | bc -l)"
done
