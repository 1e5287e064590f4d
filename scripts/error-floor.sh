#!/usr/bin/env bash
# The error floor: shear-warp's PSNR against the reference ray caster over a grid of sampling
# densities, supersampling within slices (ss, rows) by samples per slice spacing along the ray
# (z, columns), on every view of the compare report, with the trilinear ray caster at steps
# 0.5 and 0.25 beside it. One run; early termination off.
#
# usage: scripts/error-floor.sh OUT.csv [compare options: a volume, --scene, --size, ...]
# e.g.   scripts/error-floor.sh /tmp/floor.csv --scene data/volpack-example.toml --size 512
set -euo pipefail
out=$1
shift
bin=${SHEARWARP:-target/release/shearwarp}
methods=""
for ss in 1 2 4 8; do
  for z in 1 2 4 8; do
    methods="$methods,sw-ss$ss-z$z"
  done
done
methods="${methods#,},rc-step0.5,rc-step0.25"
"$bin" compare "$@" --methods "$methods" --reps 1 --csv "$out" >/dev/null
# Columns: method,interp,step,early,view,ms,rmse,psnr,maxerr,ssim
awk -F, 'NR > 1 {
    view = $5; if (!(view in seen)) { seen[view] = 1; order[++nv] = view }
    if ($1 == "raycast") { rc[view] = rc[view] sprintf("  step %s: %.1f dB %.0f ms", $3, $8, $6); next }
    ss = 1; z = 1
    if (match($1, /-ss[0-9]+/)) ss = substr($1, RSTART + 3, RLENGTH - 3)
    if (match($1, /-z[0-9]+/)) z = substr($1, RSTART + 2, RLENGTH - 2)
    psnr[view, ss, z] = $8; ms[view, ss, z] = $6
  }
  END {
    for (i = 1; i <= nv; i++) {
      v = order[i]
      printf "%s: PSNR dB (ms), rows ss, columns z; ray caster trilinear%s\n", v, rc[v]
      printf "%6s", "ss\\z"; for (z = 1; z <= 8; z *= 2) printf " %16d", z; printf "\n"
      for (ss = 1; ss <= 8; ss *= 2) {
        printf "%6d", ss
        for (z = 1; z <= 8; z *= 2) printf " %7.1f (%6.0f)", psnr[v, ss, z], ms[v, ss, z]
        printf "\n"
      }
    }
  }' "$out"
