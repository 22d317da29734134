#!/usr/bin/env bash
# The suite N times while both cores are kept busy: finds tests whose outcome depends on timing or load.
#   bash scripts/test-stress.sh [N] [pytest args...]     (make test-stress N=5)
# Starts one busy loop per core (nice 0, like the suite's own work), runs `pytest -q` N times, prints each
# run's failures and a tally per test, and stops only the loops it started (by pid).
set -uo pipefail
cd "$(dirname "$0")/.."
N=${1:-5}
shift || true
PY=${PY:-.venv/bin/python}
LOG=${LOG:-.cache/test-stress}
mkdir -p "$LOG"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null; done; }
trap cleanup EXIT INT TERM
for _ in $(seq "$(nproc)"); do
  nice -n 0 "$PY" -c "while True: pass" &
  pids+=("$!")
done
fails=0
for i in $(seq "$N"); do
  echo "[test-stress] run $i/$N under a $(nproc)-core busy load"
  "$PY" -m pytest -q -p no:cacheprovider "$@" > "$LOG/run-$i.log" 2>&1
  rc=$?
  tail -n 1 "$LOG/run-$i.log"
  grep -E '^(FAILED|ERROR) ' "$LOG/run-$i.log" | sed "s/^/[run $i] /" | tee -a "$LOG/failures.txt"
  [ "$rc" -eq 0 ] || fails=$((fails + 1))
done
echo "[test-stress] $fails of $N runs failed; per test:"
if [ -s "$LOG/failures.txt" ]; then
  sed -E 's/^\[run [0-9]+\] (FAILED|ERROR) ([^ ]+).*/\2/' "$LOG/failures.txt" | sort | uniq -c | sort -rn
fi
[ "$fails" -eq 0 ]
