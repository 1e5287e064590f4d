#!/usr/bin/env bash
# What a render option costs: interleaved rounds of the same render with and without OPTION
# (one binary), the median ms per frame of each and their ratio; then, with INSTRUCTIONS=1,
# callgrind's instructions per frame on one thread (11 frames minus 1, divided by 10), which
# the machine's noise does not move.
#
# Each round renders FRAMES frames (default 24) of each.
#
# OPTION may be several words, split at spaces ("--perspective 30").
#
# usage: scripts/option-cost.sh ROUNDS OPTION [render arguments...]
#   e.g. scripts/option-cost.sh 9 --shadows --scene data/volpack-example.toml --light -0.5,-0.3,1
#        scripts/option-cost.sh 9 --preintegrated --scene data/volpack-example.toml --size 512
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${BIN:-$here/target/release/shearwarp}
[ -x "$bin" ] || cargo build --release --quiet --manifest-path "$here/Cargo.toml"
rounds=$1
read -ra option <<<"$2"
shift 2
out=$(mktemp -d)
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then order="plain with"; else order="with plain"; fi
  for w in $order; do
    extra=()
    [ "$w" = with ] && extra=("${option[@]}")
    "$bin" render "$@" "${extra[@]}" --frames "${FRAMES:-24}" --timing --no-write 2>/dev/null |
      sed -n 's/.*ms_per_frame median \([0-9.]*\).*/\1/p' >> "$out/$w"
  done
done
med() { sort -g "$1" | awk '{v[NR]=$1} END {print v[int((NR+1)/2)]}'; }
a=$(med "$out/plain") b=$(med "$out/with")
echo "ms_per_frame median: without $a with ${option[*]} $b ratio $(awk "BEGIN {printf \"%.2f\", $b / $a}")"
if [ "${INSTRUCTIONS:-0}" = 1 ]; then
  count() { # frames extra... -> instructions
    local n=$1
    shift
    RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null \
      "$bin" render "$@" --frames "$n" --no-write 2>&1 >/dev/null |
      sed -n 's/.*Collected : *\([0-9]*\).*/\1/p'
  }
  per() { echo $(( ($(count 11 "$@") - $(count 1 "$@")) / 10 )); }
  pa=$(per "$@") pb=$(per "$@" "${option[@]}")
  echo "instructions per frame: without $pa with ${option[*]} $pb ratio $(awk "BEGIN {printf \"%.2f\", $pb / $pa}")"
fi
rm -rf "$out"
