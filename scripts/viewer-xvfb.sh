# Sourced by the viewer's measuring scripts: builds shearwarp, starts an Xvfb server on a free
# display for a SIZE² window (stopped on exit), sets DISPLAY, and defines
# `start_viewer ARGS...`, which starts `shearwarp view --size SIZE --stats ARGS` writing to
# $log, waits for its window ($wid) and its first refined frame, and leaves its pid in $pid.
# Needs Xvfb and xdotool (apt-get install xvfb xdotool libxkbcommon-x11-0).
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# SW=BINARY measures another build (for A/B rounds); else this tree's, built now.
if [ -z "${SW:-}" ]; then
  cargo build --release --quiet --manifest-path "$here/Cargo.toml"
fi
sw=${SW:-$here/target/release/shearwarp}
# Xvfb picks a free display and writes its number once it accepts connections.
log=$(mktemp)
dfile=$(mktemp)
Xvfb -displayfd 1 -screen 0 "$((size + 64))x$((size + 64))x24" -nolisten tcp >"$dfile" 2>/dev/null &
xvfb=$!
trap 'kill $xvfb 2>/dev/null; rm -f "$log" "$dfile"' EXIT
for _ in $(seq 100); do [ -s "$dfile" ] && break; sleep 0.1; done
n=$(head -1 "$dfile")
[ -n "$n" ] || { echo "Xvfb printed no display number" >&2; exit 1; }
export DISPLAY=:$n
start_viewer() {
  "$sw" view --size "$size" --stats "$@" >"$log" &
  pid=$!
  wid=$(xdotool search --sync --name "shearwarp view" | head -1)
  for _ in $(seq 600); do grep -q ' rest$' "$log" && break; sleep 0.1; done
}
