#!/usr/bin/env bash
# Resident memory of a command over time: runs it and prints, every INTERVAL seconds
# (default 0.05), the seconds since the start, its resident memory (VmRSS) and the part of it
# that is anonymous memory and mapped files (RssAnon, RssFile), in MB; the last line is the
# command's peak (VmHWM). Shows which phase of a run holds the peak.
#
# usage: INTERVAL=0.05 scripts/rss-trace.sh COMMAND [ARGS...]
set -euo pipefail
interval=${INTERVAL:-0.05}
"$@" >/dev/null 2>&1 &
pid=$!
start=$(date +%s.%N) hwm=0
while kill -0 "$pid" 2>/dev/null; do
  if status=$(cat /proc/"$pid"/status 2>/dev/null); then
    rss=$(awk '/^(VmRSS|RssAnon|RssFile)/ {printf "%d ", $2 / 1024}' <<<"$status")
    h=$(awk '/^VmHWM/ {print int($2 / 1024)}' <<<"$status")
    [ -n "$h" ] && hwm=$h
    [ -n "$rss" ] && printf '%.2f %s\n' "$(echo "$(date +%s.%N) - $start" | bc -l)" "$rss"
  fi
  sleep "$interval"
done
wait "$pid" || echo "exit status $?"
echo "peak $hwm MB"
