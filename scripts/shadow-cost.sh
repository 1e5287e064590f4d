#!/usr/bin/env bash
# What one-pass shadows cost: scripts/option-cost.sh with --shadows.
#
# usage: scripts/shadow-cost.sh ROUNDS [render arguments...]
#   e.g. scripts/shadow-cost.sh 9 --scene data/volpack-example.toml --light -0.5,-0.3,1
#        INSTRUCTIONS=1 scripts/shadow-cost.sh 5 --scene data/volpack-example.toml \
#          --light -0.5,-0.3,1 --max-opacity 1
set -euo pipefail
rounds=$1
shift
exec "$(dirname "$0")/option-cost.sh" "$rounds" --shadows "$@"
