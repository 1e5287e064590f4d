#!/usr/bin/env bash
# Interleaved A/B timing of two shearwarp binaries on the same render: ROUNDS rounds, each
# running A then B (then B then A, alternately), printing each run's --timing line, then the
# median of each figure per binary. On a noisy machine only interleaved runs compare.
#
# usage: scripts/ab.sh BINARY_A BINARY_B ROUNDS [render arguments...]
#   e.g. scripts/ab.sh old/shearwarp target/release/shearwarp 5 --scene data/volpack-example.toml \
#          --volume /tmp/vp/brain-x4.raw --dims 512,512,336 --type u8 --size 1024 --frames 12
set -euo pipefail
a=$1 b=$2 rounds=$3
shift 3
out=$(mktemp -d)
for r in $(seq 1 "$rounds"); do
  if [ $((r % 2)) = 1 ]; then order="a b"; else order="b a"; fi
  for w in $order; do
    bin=$a; [ "$w" = b ] && bin=$b
    line=$("$bin" render "$@" --timing --no-write 2>/dev/null | tr '\n' ' ')
    echo "$w: $line"
    echo "$line" >> "$out/$w"
  done
done
med() { sort -g | awk '{v[NR]=$1} END {print v[int((NR+1)/2)]}'; }
for w in a b; do
  frame=$(sed -n 's/.*ms_per_frame median \([0-9.]*\).*/\1/p' "$out/$w" | med)
  prep=$(sed -n 's/.*preprocess_ms \([0-9.]*\).*/\1/p' "$out/$w" | med)
  echo "median $w: ms_per_frame $frame preprocess_ms $prep"
done
rm -rf "$out"
