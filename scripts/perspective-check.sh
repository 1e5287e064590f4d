#!/usr/bin/env bash
# Renders a fixed set of perspective views with one shearwarp binary into a folder (16-bit
# PNGs), so that two builds' perspective images can be compared: `--compare A B` prints each
# pair's `shearwarp diff` (grey levels of 255) and fails when any differs by more than MAX
# levels (default 0: bit for bit).
#
# usage: scripts/perspective-check.sh BINARY OUTDIR
#        [MAX=0.5] scripts/perspective-check.sh --compare DIR_A DIR_B
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
if [ "${1:-}" = "--compare" ]; then
  a=$2 b=$3 bad=0
  sw=$here/target/release/shearwarp
  for f in "$a"/*.png; do
    name=$(basename "$f")
    line=$("$sw" diff "$f" "$b/$name")
    echo "$name: $line"
    if [ "${MAX:-0}" = 0 ]; then
      cmp -s "$f" "$b/$name" || bad=1
    else
      max=$(echo "$line" | sed -n 's/.*max abs diff \([0-9.]*\).*/\1/p')
      awk -v m="$max" -v t="$MAX" 'BEGIN { exit !(m <= t) }' || bad=1
    fi
  done
  [ $bad = 0 ] && echo "all within ${MAX:-0}"
  exit $bad
fi
sw=$(readlink -f "$1")
out=$2
mkdir -p "$out"
scene=$here/data/volpack-example.toml
r() { # name, then render arguments
  local name=$1
  shift
  "$sw" render --bits 16 "$@" -o "$out/$name" >/dev/null 2>&1 || echo "render failed: $name" >&2
}
r p30.png --scene "$scene" --size 512 --perspective 30
r p30-45.png --scene "$scene" --size 512 --perspective 30 --rotate y:45
r p30-diag.png --scene "$scene" --size 512 --perspective 30 --rotate y:45 --rotate x:35.264389682754654
r p70.png --scene "$scene" --size 400,300 --perspective 70 --rotate x:20
r p30-zoom.png --scene "$scene" --size 256 --perspective 30 --zoom 3 --pan 0.2,-0.1
r p30-noet.png --scene "$scene" --size 256 --perspective 30 --max-opacity 1
r p30-fog.png --scene "$scene" --size 256 --perspective 30 --depth-cue 1,1.5 --rotate y:120
r p30-ss2.png --scene "$scene" --size 256 --perspective 30 --supersample 2
r p20-colour.png --scene "$scene" --size 256 --perspective 20 --color 0:0.2:0.3:1,255:1:0.8:0.2 --rotate y:200
r p20-bg.png --scene "$scene" --size 256 --perspective 20 --background 0.2,0.4,0.1 --rotate x:-60
r demo-p40.png --perspective 40 --size 300
