#!/usr/bin/env bash
# Renders pre-integrated scenes with two binaries and reports whether each pair of images is
# bitwise identical: for changes to the pre-integrated compositor that must not change what
# it composites.  Usage: scripts/pre-equal.sh BINARY_A BINARY_B OUTDIR [CT_NHDR]
set -euo pipefail
a=$1 b=$2 out=$3 ct=${4:-}
mkdir -p "$out"
here=$(cd "$(dirname "$0")/.." && pwd)
stiff=("$here/data/ml64.nrrd" --opacity 0:0,127:0,128:0.6,255:0.6 --preset grey
    --light 0.3,0.3,1 --rotate y:130 --rotate x:-15 --size 256)
scenes=(
    "brain|--scene $here/data/volpack-example.toml --size 384"
    "brain-ss2z2|--scene $here/data/volpack-example.toml --size 384 --supersample 2 --slice-samples 2"
    "brain-clip|--scene $here/data/volpack-example.toml --size 384 --clip 0.3,0,1,5 --crop 10:120,:,:"
    "brain-45|--scene $here/data/volpack-example.toml --size 384 --rotate y:45 --slice-samples 3"
    "stiff|${stiff[*]}"
    "stiff-ss2z2|${stiff[*]} --supersample 2 --slice-samples 2"
    "stiff-unlit|${stiff[*]} --no-shading --rotate y:20"
)
if [[ -n $ct ]]; then
    scenes+=("ct-normals|$ct --view left --rotate y:30 --size 384 --sample-normals"
        "ct-normals-z2|$ct --view left --rotate y:30 --size 384 --sample-normals --slice-samples 2")
fi
same=0 diff=0
for s in "${scenes[@]}"; do
    name=${s%%|*} args=${s#*|}
    # shellcheck disable=SC2086
    "$a" render $args --preintegrated -o "$out/$name-a.png" >/dev/null
    # shellcheck disable=SC2086
    "$b" render $args --preintegrated -o "$out/$name-b.png" >/dev/null
    if cmp -s "$out/$name-a.png" "$out/$name-b.png"; then
        echo "$name identical"; same=$((same + 1))
    else
        echo "$name DIFFERS"; diff=$((diff + 1))
    fi
done
echo "$same identical, $diff differ"
[[ $diff == 0 ]]
