#!/usr/bin/env bash
# Renders a fixed set of check scenes with one shearwarp binary into a folder, so that two
# builds can be compared bit for bit (a refactor must not change one output bit).
#
# usage: scripts/bitwise-check.sh BINARY OUTDIR [VOLDIR]
#        scripts/bitwise-check.sh --compare DIR_A DIR_B
# VOLDIR, when given, holds brain-x2.raw and brain-x4.raw (as ../shared/bench/volpack/run.sh
# writes them): their turntables are rendered too.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
if [ "${1:-}" = "--compare" ]; then
  a=$2 b=$3 bad=0 n=0
  for f in "$a"/*; do
    name=$(basename "$f")
    n=$((n + 1))
    if ! cmp -s "$f" "$b/$name"; then echo "DIFFERS: $name"; bad=1; fi
  done
  [ "$(ls "$a" | wc -l)" = "$(ls "$b" | wc -l)" ] || { echo "file counts differ"; bad=1; }
  [ $bad = 0 ] && echo "all $n files bitwise identical"
  exit $bad
fi
sw=$(readlink -f "$1")
out=$2
vols=${3:-}
mkdir -p "$out"
scene=$here/data/volpack-example.toml
d=$here/data
r() { # name, then render arguments
  local name=$1
  shift
  "$sw" render "$@" -o "$out/$name" >/dev/null 2>&1 || echo "render failed: $name" >&2
}
r demo.png
r demo16.png --bits 16
r vp.png --scene "$scene"
r vp16.png --scene "$scene" --bits 16
r vp-ss2.png --scene "$scene" --size 512 --supersample 2 --slice-samples 2
r vp-nearest.png --scene "$scene" --interp nearest --bits 16
r vp-45.png --scene "$scene" --rotate y:45
r vp-diag.png --scene "$scene" --rotate y:45 --rotate x:35.264389682754654
r vp-noet.png --scene "$scene" --max-opacity 1 --bits 16
r vp-nodc.png --scene "$scene" --no-depth-cue --size 300,200
r vp-zoom.png --scene "$scene" --zoom 3.5 --rotate x:70
# (One thread: older builds compressed EXR blocks in parallel, in the order they finished.)
RAYON_NUM_THREADS=1 r vp.exr --scene "$scene" --rotate z:20
for m in mip minip average; do
  r "sl-$m.png" "$d/shepp-logan-64.nrrd" --mode $m --preset grey --rotate y:30 --bits 16
  r "sl-$m-ss.png" "$d/shepp-logan-64.nrrd" --mode $m --preset grey --rotate y:30 --supersample 3
done
r ml-colour.png "$d/ml64.nrrd" --preset ct-bone --rotate y:130 --rotate x:-15 --size 256
r ml-step.png "$d/ml64.nrrd" --opacity 0:0,127:0,128:0.6,255:0.6 --preset grey \
  --light 0.3,0.3,1 --rotate y:130 --rotate x:-15 --size 256 --bits 16
r ml-lights.png "$d/marschner-lobb-41.nrrd" --preset mr --light 1,0,0.3,1,0.5,0.5 \
  --light -1,0.2,1,0.2,0.4,1 --material 0.1,0.6,0.5,7.5 --two-sided --background 0.2,0.3,0.4
r sphere-rgba.png "$d/sphere-32.nrrd" --preset mr --background transparent --rotate x:-100 --slice-samples 3
r sphere-noshade.png "$d/sphere-32.nrrd" --preset grey --no-shading --grey --size 77,131
r turn.png --scene "$scene" --frames 8 --step-deg 47
# One-pass shadows: grey and colour light, with and without early termination, supersampled,
# cut.
sh=(--shadows --light -0.5,-0.3,1)
r vp-shadow.png --scene "$scene" "${sh[@]}" --bits 16
r vp-shadow-noet.png --scene "$scene" "${sh[@]}" --max-opacity 1 --bits 16
r vp-shadow-ss2.png --scene "$scene" "${sh[@]}" --size 512 --supersample 2 --slice-samples 2
r vp-shadow-crop.png --scene "$scene" "${sh[@]}" --crop 10:70,:,: --bits 16
r vp-shadow-turn.png --scene "$scene" --shadows --light 0.4,-0.6,1 --frames 6 --step-deg 7
r ml-shadow.png "$d/marschner-lobb-41.nrrd" --preset mr --light 0.3,0.2,1,1,0.5,0.5 \
  --light -1,0.2,1,0.2,0.4,1 --shadows --rotate y:20 --bits 16
# Cuts, perspective and pre-integration: paths that read the encoding's spans.
r vp-crop.png --scene "$scene" --crop 10:100,:,20: --bits 16
r vp-clip.png --scene "$scene" --clip 1,0.5,0,-5 --slice-samples 2 --bits 16
r vp-persp.png --scene "$scene" --perspective 30 --size 300 --bits 16
r vp-persp-ss.png --scene "$scene" --perspective 50 --rotate y:80 --supersample 2 --bits 16
r ml-pre.png "$d/ml64.nrrd" --opacity 0:0,127:0,128:0.6,255:0.6 --preset grey --preintegrated \
  --rotate y:30 --size 200 --bits 16
if [ -n "$vols" ]; then
  r x2.png --scene "$scene" --volume "$vols/brain-x2.raw" --dims 256,256,168 --type u8 \
    --size 512 --frames 6 --step-deg 30
  r x4.png --scene "$scene" --volume "$vols/brain-x4.raw" --dims 512,512,336 --type u8 \
    --size 1024 --frames 3 --step-deg 40 --bits 16
fi
"$sw" render --scene "$scene" --write-scene "$out/scene.toml" >/dev/null
# The volume writers, every format, from a phantom and from a file read back.
for f in ml.nrrd ml.nhdr ml.mhd ml.mha ml.den ml.raw; do
  "$sw" phantom marschner-lobb --size 19 -o "$out/$f" >/dev/null 2>&1 || echo "phantom failed: $f" >&2
done
"$sw" phantom shepp-logan --size 17 -o "$out/slz.nrrd" --compress >/dev/null 2>&1
"$sw" phantom sphere --size 9 -o "$out/spz.mha" --compress >/dev/null 2>&1
"$sw" phantom slab --size 8 --type i16 -o "$out/slab16.nhdr" --compress >/dev/null 2>&1
"$sw" phantom sphere --size 8 --type f32 -o "$out/sphere32.mhd" >/dev/null 2>&1
echo "wrote $(ls "$out" | wc -l) files to $out"
