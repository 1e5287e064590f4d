#!/usr/bin/env bash
# Instructions per frame of each stage (callgrind, one thread): the difference between 11 and
# 1 repetitions of a stage of the stages example, divided by 10. Repeatable whatever else the
# machine does, so it confirms what noisy timings suggest.
#
# usage: scripts/instructions.sh [STAGES_BINARY] [SW_VOLUME]
#   STAGES_BINARY defaults to target/release/examples/stages (built when missing);
#   SW_VOLUME (e.g. /tmp/vp/brain-x2.raw,256,256,168,512) profiles another volume.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${1:-$here/target/release/examples/stages}
if [ ! -x "$bin" ]; then
  cargo build --release --quiet --example stages --manifest-path "$here/Cargo.toml"
fi
[ -n "${2:-}" ] && export SW_VOLUME=$2
count() { # stage reps -> instructions
  RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null \
    "$bin" "$1" "$2" 2>&1 >/dev/null | sed -n 's/.*Collected : *\([0-9]*\).*/\1/p'
}
for stage in render composite warp shade; do
  a=$(count "$stage" 11)
  b=$(count "$stage" 1)
  echo "$stage $(( (a - b) / 10 ))"
done
