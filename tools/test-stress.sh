#!/usr/bin/env bash
# The default suite N times back to back (default 3) while two busy processes load both cores.
# The busy processes are started here and stopped on any exit. Exit status: 0 only if every
# round passed. Usage: tools/test-stress.sh [ROUNDS] (from the repository root, after make's set-up).
set -uo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
busy=()
stop_busy() { for pid in "${busy[@]}"; do kill "$pid" 2>/dev/null; done; wait 2>/dev/null; }
trap stop_busy EXIT
for _ in 1 2; do
    python3 -c 'while True: pass' &
    busy+=($!)
done
echo "test-stress: ${#busy[@]} busy processes (pids ${busy[*]}) on $(nproc) cores; $rounds rounds" >&2
passed=0
for r in $(seq 1 "$rounds"); do
    start=$(date +%s)
    if make --no-print-directory test; then
        passed=$((passed + 1)); verdict=passed
    else
        verdict=FAILED
    fi
    echo "test-stress: round $r/$rounds $verdict in $(( $(date +%s) - start )) s" >&2
done
echo "test-stress: $passed of $rounds rounds passed" >&2
[ "$passed" -eq "$rounds" ]
