#!/usr/bin/env bash
# Renders VolPack's example scene with VolPack (through ../shared/bench/volpack/run.sh) and
# with shearwarp, at 1x, 2x and 4x, and reports the RMSE in grey levels between the first
# frames, plus both renderers' frame times from the same run.
#
# usage: scripts/volpack-compare.sh [OUTDIR]     (default /tmp/volpack-bench)
# Needs libvolpack1-dev (run.sh installs it) and a release build of shearwarp.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-/tmp/volpack-bench}
shared=${SHEARWARP_SHARED:-$here/../shared}
cargo build --release --quiet --manifest-path "$here/Cargo.toml"
sw=$here/target/release/shearwarp
echo "== VolPack (one core)"
bash "$shared/bench/volpack/run.sh" "$out"
scene=$here/data/volpack-example.toml
echo "== shearwarp"
"$sw" render --scene "$scene" -o "$out/shearwarp-x1.png" --frames 1
"$sw" render --scene "$scene" --volume "$out/brain-x2.raw" --dims 256,256,168 --type u8 --size 512 -o "$out/shearwarp-x2.png"
"$sw" render --scene "$scene" --volume "$out/brain-x4.raw" --dims 512,512,336 --type u8 --size 1024 -o "$out/shearwarp-x4.png"
for s in 1 2 4; do
  printf 'x%s: ' "$s"
  "$sw" diff "$out/volpack-x$s.pgm" "$out/shearwarp-x$s.png" --side-by-side "$out/compare-x$s.png"
done
echo "side-by-side images (VolPack | shearwarp | 4x difference): $out/compare-x{1,2,4}.png"
