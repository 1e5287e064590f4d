#!/usr/bin/env bash
# Frames per second of `shearwarp view` while the view turns, presentation included: an Xvfb
# server, the viewer with --stats, and xdotool dragging the arcball round a circle, a turn a
# second, for about DRAG_S seconds (a motion every STEP_S seconds, default 0.004: more often
# than any frame comes), then `q`. The viewer
# prints the rate over the gaps between the frames it showed while moving, and the median
# render and presentation times of those frames.
#
# usage: scripts/viewer-fps.sh SIZE [VIEW OPTIONS...]
#   scripts/viewer-fps.sh 512                      (the built-in demo, 512 x 512)
#   scripts/viewer-fps.sh 1024 --scene data/volpack-example.toml \
#       --volume /tmp/volpack-bench/brain-x4.raw --dims 512,512,336 --type u8
# Needs Xvfb and xdotool (apt-get install xvfb xdotool libxkbcommon-x11-0).
set -euo pipefail
size=$1
shift
drag_s=${DRAG_S:-4}
step_s=${STEP_S:-0.004}
# shellcheck source=scripts/viewer-xvfb.sh
. "$(dirname "$0")/viewer-xvfb.sh"
start_viewer "$@"
# A circle of radius size/4 about the centre, one turn a second.
steps=$(awk -v d="$drag_s" -v s="$step_s" 'BEGIN { print int(d / s) }')
moves=$(awk -v n="$steps" -v c="$((size / 2))" -v r="$((size / 4))" -v w="$wid" -v dt="$step_s" 'BEGIN {
  for (i = 0; i < n; i++) {
    a = 2 * 3.14159265 * i * dt
    printf "mousemove --window %s %d %d sleep %s ", w, c + r * cos(a), c + r * sin(a), dt
  }
}')
# HOLD=ctrl drags the transfer function's window and level instead (a reclassification
# per frame), HOLD=shift pans.
hold=${HOLD:-}
[ -n "$hold" ] && xdotool windowfocus --sync "$wid" keydown "$hold"
# shellcheck disable=SC2086
xdotool mousemove --window "$wid" "$((size / 2 + size / 4))" "$((size / 2))" mousedown 1 $moves mouseup 1
[ -n "$hold" ] && xdotool keyup "$hold"
sleep 1
xdotool windowfocus --sync "$wid" key q
wait "$pid"
echo "size $size: $(grep '^moving_frames' "$log")"
[ -n "${FRAMES_LOG:-}" ] && cp "$log" "$FRAMES_LOG"
true
