#!/usr/bin/env bash
# VolPack's example scene, rendered by VolPack (through ../shared/bench/volpack/run.sh) and by
# shearwarp in the same run, at 1x, 2x and 4x: frame times (median over the same turntables:
# 72, 36 and 12 frames, 5 degrees apart), preprocessing (VolPack's vpClassifyVolume, and its
# whole preprocessing with vpVolumeNormals, from scripts/volpack-prep.c), and the RMSE in grey
# levels between the first frames.
#
# usage: scripts/volpack-compare.sh [OUTDIR]     (default /tmp/volpack-bench)
# Needs libvolpack1-dev (run.sh installs it) and builds shearwarp in release mode.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-/tmp/volpack-bench}
shared=${SHEARWARP_SHARED:-$here/../shared}
cargo build --release --quiet --manifest-path "$here/Cargo.toml"
sw=$here/target/release/shearwarp
scene=$here/data/volpack-example.toml
echo "== VolPack (one core)"
bash "$shared/bench/volpack/run.sh" "$out"
# VolPack's whole preprocessing (gradients and normals, then classification and RLE): the
# harness's prep_ms times vpClassifyVolume only.
gcc -O2 -o "$out/volpack-prep" "$here/scripts/volpack-prep.c" -lvolpack -lm
"$out/volpack-prep" "$out/brain-x1.raw" 128 128 84
"$out/volpack-prep" "$out/brain-x2.raw" 256 256 168
"$out/volpack-prep" "$out/brain-x4.raw" 512 512 336
vol() {
  case $1 in
    1) echo "" ;;
    2) echo "--volume $out/brain-x2.raw --dims 256,256,168 --type u8 --size 512" ;;
    4) echo "--volume $out/brain-x4.raw --dims 512,512,336 --type u8 --size 1024" ;;
  esac
}
frames() { case $1 in 1) echo 72 ;; 2) echo 36 ;; 4) echo 12 ;; esac; }
for s in 1 2 4; do
  echo "== shearwarp x$s"
  # shellcheck disable=SC2046
  "$sw" render --scene "$scene" $(vol $s) -o "$out/shearwarp-x$s.png" 2>/dev/null
  for t in 2 1; do
    printf 'threads %s: ' "$t"
    # shellcheck disable=SC2046
    RAYON_NUM_THREADS=$t "$sw" render --scene "$scene" $(vol $s) --frames "$(frames $s)" --step-deg 5 --timing --no-write | tr '\n' ' '
    echo
  done
  printf 'image: '
  "$sw" diff "$out/volpack-x$s.pgm" "$out/shearwarp-x$s.png" --side-by-side "$out/compare-x$s.png"
done
echo "side-by-side images (VolPack | shearwarp | 4x difference): $out/compare-x{1,2,4}.png"
