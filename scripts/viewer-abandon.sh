#!/usr/bin/env bash
# How soon `shearwarp view` gives up a refinement when the view moves again: the rest quality
# set to ss4-z4 (key 4: about 64 classic frames of work), then CYCLES times a short drag, a
# release (the refinement starts) and PAUSE_S seconds later the next drag. Prints, for the
# first frame of each drag after the first, the time from the input to the frame on the
# screen (latency_ms), and the refinement stages shown in all. A refinement that ran to the
# end would hold that frame back by its whole cost.
#
# usage: scripts/viewer-abandon.sh SIZE [VIEW OPTIONS...]    (as scripts/viewer-fps.sh)
set -euo pipefail
size=$1
shift
cycles=${CYCLES:-5}
pause_s=${PAUSE_S:-0.3}
# shellcheck source=scripts/viewer-xvfb.sh
. "$(dirname "$0")/viewer-xvfb.sh"
start_viewer "$@"
xdotool windowfocus --sync "$wid" key 4
sleep 0.5
c=$((size / 2))
for _ in $(seq "$cycles"); do
  xdotool mousemove --window "$wid" "$c" "$c" mousedown 1 \
    mousemove --window "$wid" "$((c + 10))" "$c" sleep 0.05 \
    mousemove --window "$wid" "$((c + 20))" "$((c + 5))" sleep 0.05 \
    mousemove --window "$wid" "$((c + 30))" "$((c + 10))" mouseup 1
  sleep "$pause_s"
done
sleep 0.5
xdotool windowfocus --sync "$wid" key q
wait "$pid"
[ -n "${FRAMES_LOG:-}" ] && cp "$log" "$FRAMES_LOG"
# The first moving frame after frames at rest opens a drag.
awk '/^frame/ && / moving$/ { if (!moving) { d++; if (d > 1) print "drag " d ": first frame " $9 " ms after the input" } moving = 1; next }
     /^frame/ { moving = 0 }
     /^frame/ && !/ ss1-z1 / { refined[$3]++ }
     END { for (q in refined) print "refinement frames shown at " q ": " refined[q] }' "$log"
