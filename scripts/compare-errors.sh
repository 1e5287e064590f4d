#!/usr/bin/env bash
# Two `shearwarp compare --csv` files compared on everything but their time column: a change
# that must not move an image leaves every error figure identical.
#
# usage: scripts/compare-errors.sh A.csv B.csv
set -euo pipefail
strip() { # drop the column named ms
  awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "ms") t = i }
           { out = ""; for (i = 1; i <= NF; i++) if (i != t) out = out (out == "" ? "" : ",") $i; print out }' "$1"
}
if diff <(strip "$1") <(strip "$2") >/dev/null; then
  echo "identical outside the time column: $(($(wc -l < "$1") - 1)) rows"
else
  diff <(strip "$1") <(strip "$2") | head -20
  exit 1
fi
