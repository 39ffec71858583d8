#!/usr/bin/env bash
# Resident memory of the daemon on the wall clock, with memory locked and without, side by side
# (`make bench-memory`): the simulated Go2 paced by the wall clock (`--realtime`) and the LCM
# backend against the bridge emulator (runtime/config/lcm_emulated.toml), DURATION_S seconds
# each (60 by default). Prints VmHWM (peak resident set) read from /proc/PID/status once a
# second until the daemon exits, and the locked/unlocked ratio. Runs
# with --force: a loaded build machine can fail the start-up analysis, and memory is measured.
# The goal for the locked daemon is at most 64 MiB on every backend.
set -euo pipefail

BIN=${BIN:-./target/release/dribble-rt}
DURATION_S=${DURATION_S:-60}
OUT=${OUT:-out/bench-memory}
mkdir -p "$OUT"

# The last VmHWM (kB) of PID, sampled every second until it exits.
watch_memory() {
    local pid=$1 hwm=0 line
    while kill -0 "$pid" 2>/dev/null; do
        if line=$(grep '^VmHWM:' "/proc/$pid/status" 2>/dev/null); then
            hwm=$(awk '{print $2}' <<<"$line")
        fi
        sleep 1
    done
    echo "$hwm"
}

# One run: backend name, lock mode (locked|unlocked), then the dribble-rt run arguments.
measure() {
    local name=$1 mode=$2
    shift 2
    local extra=()
    [[ $mode == unlocked ]] && extra=(--no-lock-memory)
    "$BIN" run "$@" --force --duration "$DURATION_S" --telemetry "$OUT/$name-$mode.tlm" "${extra[@]}" \
        >"$OUT/$name-$mode.out" 2>"$OUT/$name-$mode.err" &
    local pid=$!
    local result
    result=$(watch_memory "$pid")
    if ! wait "$pid"; then
        echo "$name ($mode) failed; see $OUT/$name-$mode.err" >&2
        exit 1
    fi
    echo "$result"
}

mib() { awk -v kb="$1" 'BEGIN { printf "%.1f", kb / 1024 }'; }

printf '%-22s %16s %16s %8s\n' backend "locked VmHWM" "unlocked VmHWM" ratio
for backend in sim lcm; do
    case $backend in
        sim) args=(--config runtime/config/sim.toml --realtime) ;;
        lcm) args=(--config runtime/config/lcm_emulated.toml) ;;
    esac
    locked_hwm=$(measure "$backend" locked "${args[@]}")
    unlocked_hwm=$(measure "$backend" unlocked "${args[@]}")
    ratio=$(awk -v a="$locked_hwm" -v b="$unlocked_hwm" 'BEGIN { printf "%.2f", a / b }')
    label="$backend ($DURATION_S s)"
    printf '%-22s %12s MiB %12s MiB %8s\n' "$label" "$(mib "$locked_hwm")" \
        "$(mib "$unlocked_hwm")" "$ratio"
    if (( locked_hwm > 64 * 1024 )); then
        echo "  $backend: locked VmHWM above the 64 MiB goal" >&2
    fi
done
