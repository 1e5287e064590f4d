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
here=$(cd "$(dirname "$0")/.." && pwd)
size=$1
shift
cycles=${CYCLES:-5}
pause_s=${PAUSE_S:-0.3}
cargo build --release --quiet --manifest-path "$here/Cargo.toml"
sw=$here/target/release/shearwarp
n=150
while [ -e "/tmp/.X$n-lock" ]; do n=$((n + 1)); done
Xvfb ":$n" -screen 0 "$((size + 64))x$((size + 64))x24" -nolisten tcp >/dev/null 2>&1 &
xvfb=$!
log=$(mktemp)
trap 'kill $xvfb 2>/dev/null; rm -f "$log"' EXIT
for _ in $(seq 50); do [ -e "/tmp/.X11-unix/X$n" ] && break; sleep 0.1; done
export DISPLAY=:$n
"$sw" view --size "$size" --stats "$@" >"$log" &
pid=$!
wid=$(xdotool search --sync --name "shearwarp view" | head -1)
for _ in $(seq 600); do grep -q ' rest$' "$log" && break; sleep 0.1; done
xdotool windowfocus --sync "$wid" key 4
sleep 0.5
c=$((size / 2))
for i in $(seq "$cycles"); do
  xdotool mousemove --window "$wid" "$c" "$c" mousedown 1 \
    mousemove --window "$wid" "$((c + 10))" "$c" sleep 0.05 \
    mousemove --window "$wid" "$((c + 20))" "$((c + 5))" sleep 0.05 \
    mousemove --window "$wid" "$((c + 30))" "$((c + 10))" mouseup 1
  sleep "$pause_s"
done
sleep 0.5
xdotool windowfocus --sync "$wid" key q
wait "$pid"
# The first moving frame after frames at rest opens a drag.
awk '/^frame/ && / moving$/ { if (!moving) { d++; if (d > 1) print "drag " d ": first frame " $9 " ms after the input" } moving = 1; next }
     /^frame/ { moving = 0 }
     /^frame/ && !/ ss1-z1 / { refined[$3]++ }
     END { for (q in refined) print "refinement frames shown at " q ": " refined[q] }' "$log"
