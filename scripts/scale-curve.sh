#!/usr/bin/env bash
# The scale curve: VolPack's example scene on brainsmall resampled 1x, 2x, 4x, 8x and 16x per
# axis (VolPack's own linear resampling, ../shared/bench/volpack/vpbench.c), rendered with
# the default options at 1024² and 2048²: load and preprocessing time, the median frame
# time, the encoding's bytes and the peak resident memory, one row per volume and size.
# The 16x volume is 2048x2048x1344 u8, 5.6 GB: the folder needs about 6.4 GB.
#
# usage: scripts/scale-curve.sh BINARY VOLDIR [SCALES]   (SCALES default "1 2 4 8 16")
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
sw=$(readlink -f "$1") dir=$2 scales=${3:-1 2 4 8 16}
frames=${FRAMES:-7}
mkdir -p "$dir"
den=$here/../shared/data/brainsmall.den
if [ ! -x "$dir/vpbench" ]; then
  [ -f /usr/include/volpack.h ] || (apt-get update -qq && apt-get install -y -qq libvolpack1-dev) >/dev/null
  gcc -O2 -o "$dir/vpbench" "$here/../shared/bench/volpack/vpbench.c" -lvolpack -lm
fi
echo "| scale | volume | file MB | size | load s | preprocess s | frame ms (median of $frames) | encoded MB | peak RSS MB | RSS / file |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for s in $scales; do
  n=(128 128 84)
  dims="$((n[0] * s)),$((n[1] * s)),$((n[2] * s))"
  vol=$dir/brain-x$s.raw
  [ -f "$vol" ] || "$dir/vpbench" "$den" 62 128 128 84 -scale "$s" -dump "$vol" >/dev/null
  bytes=$(stat -c %s "$vol")
  for size in 1024 2048; do
    # A still view (--step-deg 0): every frame the same principal axis, as a user turning
    # the volume by a few degrees sees; the first frame pays for the one encoding.
    line=$("$sw" render "$vol" --dims "$dims" --type u8 --scene "$here/data/volpack-example.toml" \
      --size "$size" --frames "$frames" --step-deg 0 --timing --no-write 2>&1 | tr '\n' ' ')
    get() { sed -n "s/.*$1 \([0-9.]*\).*/\1/p" <<<"$line"; }
    med=$(get "ms_per_frame median")
    if [ -z "$med" ]; then
      echo "| ${s}x | ${dims//,/x} | $((bytes >> 20)) | $size | failed: $(head -c 200 <<<"$line") |"
      continue
    fi
    rss=$(get peak_rss_bytes)
    printf '| %sx | %s | %d | %d | %.2f | %.2f | %.1f | %d | %d | %.2f |\n' "$s" "${dims//,/x}" \
      $((bytes >> 20)) "$size" "$(echo "$(get load_ms) / 1000" | bc -l)" \
      "$(echo "$(get preprocess_ms) / 1000" | bc -l)" "$med" $(($(get encoded_bytes) >> 20)) \
      $((rss >> 20)) "$(echo "$rss / $bytes" | bc -l)"
  done
done
