#!/usr/bin/env bash
# Soak test of the service with planners that keep up, fall behind and die.
#
#   deploy/soak.sh [MINUTES]          (default 60; SOAK_OUT=DIR for the outputs, default target/soak)
#
# Environment: SOAK_KILL_EVERY_S (default 180), SOAK_SWAP_EVERY_S (default 60), SOAK_NO_BUILD=1
# (use the binaries already in target/release).
#
# Runs `mosts run --source synthetic` paced at 30 FPS (848x480, the embedded model) with
#   - planner A, which keeps up (examples/planner.rs),
#   - planner B, which sleeps 200 ms after each grid (it loses grids on its own side),
#     killed every 3 minutes (SIGKILL and SIGTERM in turn) and restarted 2 s later,
#   - a reference swap every minute (examples/set_reference.rs; fixtures/references/default.png
#     and, in turn, a picture that is no floor, which makes the network veto and the fail-safe
#     fall back to geometry for that minute),
# and samples, once a second, the service's RSS, CPU, open file descriptors, the iceoryx2
# shared-memory segments in /dev/shm that appeared since the start, and its status counters (its
# status line, logged every second) into OUT/soak.csv. Then SIGTERM, and a second check: a service
# killed with SIGKILL and started again must leave no segment behind after its SIGTERM either.
# OUT/summary.txt gets the figures, OUT/soak.png the plot (needs python3 with matplotlib; skipped
# with a message otherwise).
#
# Exit status 1 when a check fails: the service died, planner A lost a sequence, the publisher
# stalled (no frame for 5 s), or a shared-memory segment or node was left behind.
# Nothing else may use iceoryx2 on the machine meanwhile (segments are counted by name, by
# difference with the listing taken at the start).
set -euo pipefail
minutes="${1:-60}"
repo="$(cd "$(dirname "$0")/.." && pwd)"
out="${SOAK_OUT:-$repo/target/soak}"
bin="$repo/target/release"
mkdir -p "$out"
rm -f "$out"/*.log "$out/soak.csv" "$out/summary.txt" "$out/soak.png"

if [ -z "${SOAK_NO_BUILD:-}" ]; then
    (cd "$repo" && cargo build --release --bin mosts --example planner --example set_reference)
fi
root="$(mktemp -d /tmp/mosts-soak-XXXXXX)"
prefix="soak$$/"
cat >"$out/soak.toml" <<EOF
[synthetic]
fps = 30.0
paced = true
frames = 0

[publish]
prefix = "$prefix"
root_path = "$root"

[pipeline]
report_interval_s = 1.0
EOF
shm_list() { find /dev/shm -maxdepth 1 -name 'iox2_*' -printf '%f\n' 2>/dev/null | sort; }
shm_list >"$out/shm_before.txt"
# Segments that are not in the listing taken at the start.
new_segments() { shm_list | comm -13 "$out/shm_before.txt" - | wc -l; }
# Files under the iceoryx2 root (node and service records; the empty folders may stay).
nodes_left() { find "$root" -mindepth 1 -not -type d 2>/dev/null | wc -l; }

pids=()
cleanup() {
    for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null || true; done
}
trap cleanup EXIT

start_service() { # $1: log file
    MOSTS_LOG=info "$bin/mosts" run --config "$out/soak.toml" --source synthetic 2>>"$1" &
    svc=$!
    pids+=("$svc")
    for _ in $(seq 1 300); do
        grep -q "first frame published" "$1" 2>/dev/null && return 0
        kill -0 "$svc" 2>/dev/null || { echo "soak: service exited at start, see $1" >&2; return 1; }
        sleep 0.1
    done
    echo "soak: no frame published within 30 s, see $1" >&2
    return 1
}
planner_exe="$(readlink -f "$bin/examples/planner")"
planner() { # $1: name, then extra arguments; sets $planner_pid
    local name="$1"
    shift
    "$bin/examples/planner" --prefix "$prefix" --root "$root" "$@" >>"$out/planner_$name.log" 2>&1 &
    planner_pid=$!
    pids+=("$planner_pid")
    # Until the exec, the child is a copy of this shell, and a signal it catches then is lost:
    # wait for the planner itself before anything may signal it.
    for _ in $(seq 1 200); do
        [ "$(readlink "/proc/$planner_pid/exe" 2>/dev/null)" = "$planner_exe" ] && return 0
        sleep 0.01
    done
}

start_service "$out/service.log"
planner a
pa=$planner_pid
planner b --sleep-ms 200
pb=$planner_pid
no_floor="$repo/fixtures/models/v2_curves.png"
floor="$repo/fixtures/references/default.png"

hz=$(getconf CLK_TCK)
echo "t_s,rss_kib,cpu_pct,fds,shm_segments,fps,frames_in,published,drops,rejected,fallbacks,e2e_p50_ms,e2e_p99_ms,planner_b_kills,reference_swaps" >"$out/soak.csv"
start=$(date +%s)
end=$((start + minutes * 60))
prev_ticks=$(awk '{print $14 + $15}' "/proc/$svc/stat")
prev_t=$(date +%s.%N)
kills=0
swaps=0
kill_every=${SOAK_KILL_EVERY_S:-180}
swap_every=${SOAK_SWAP_EVERY_S:-60}
next_kill=$((start + kill_every))
next_swap=$((start + swap_every))
stalled=0
last_published=-1
last_progress=$start
fail=()
field() { # $1: key, $2: line
    sed -n "s/.*[ \"]$1=\([^ \"]*\).*/\1/p" <<<"$2"
}
while [ "$(date +%s)" -lt "$end" ]; do
    sleep 1
    now=$(date +%s)
    if ! kill -0 "$svc" 2>/dev/null; then
        fail+=("the service died at t=$((now - start)) s")
        break
    fi
    ticks=$(awk '{print $14 + $15}' "/proc/$svc/stat")
    t=$(date +%s.%N)
    cpu=$(awk -v a="$ticks" -v b="$prev_ticks" -v t1="$t" -v t0="$prev_t" -v hz="$hz" \
        'BEGIN { printf "%.1f", 100 * (a - b) / hz / (t1 - t0) }')
    prev_ticks=$ticks
    prev_t=$t
    rss=$(awk '/^VmRSS/ {print $2}' "/proc/$svc/status")
    fds=$(find "/proc/$svc/fd" -mindepth 1 -maxdepth 1 | wc -l)
    line=$(grep -a "status fps=" "$out/service.log" | tail -n 1 || true)
    published=$(field published "$line")
    echo "$((now - start)),$rss,$cpu,$fds,$(new_segments),$(field fps "$line"),$(field frames_in "$line"),$published,$(field drops "$line"),$(field rejected "$line"),$(field fallbacks "$line"),$(field e2e_p50_ms "$line"),$(field e2e_p99_ms "$line"),$kills,$swaps" >>"$out/soak.csv"
    if [ -n "$published" ] && [ "$published" != "$last_published" ]; then
        last_published=$published
        last_progress=$now
    elif [ $((now - last_progress)) -ge 5 ]; then
        stalled=1
    fi
    if [ "$now" -ge "$next_kill" ]; then
        next_kill=$((now + kill_every))
        if [ $((kills % 2)) -eq 0 ]; then sig=KILL; else sig=TERM; fi
        kill -s "$sig" "$pb" 2>/dev/null || true
        wait "$pb" 2>/dev/null || true
        kills=$((kills + 1))
        echo "--- killed with SIG$sig at t=$((now - start)) s" >>"$out/planner_b.log"
        sleep 2
        planner b --sleep-ms 200
        pb=$planner_pid
    fi
    if [ "$now" -ge "$next_swap" ]; then
        next_swap=$((now + swap_every))
        swaps=$((swaps + 1))
        if [ $((swaps % 2)) -eq 1 ]; then img=$no_floor; else img=$floor; fi
        "$bin/examples/set_reference" "$img" --id "$swaps" --prefix "$prefix" --root "$root" \
            --wait-s 5 >>"$out/set_reference.log" 2>&1 ||
            fail+=("reference swap $swaps not taken at t=$((now - start)) s")
    fi
done

# Planners first (SIGTERM: they print their summary), then the service.
kill -TERM "$pa" "$pb" 2>/dev/null || true
wait "$pa" 2>/dev/null || true
wait "$pb" 2>/dev/null || true
kill -TERM "$svc" 2>/dev/null || true
svc_rc=0
wait "$svc" || svc_rc=$?
sleep 1
left_term=$(new_segments)
nodes_term=$(nodes_left)
find "$root" -mindepth 1 -not -type d >"$out/root_left_after_sigterm.txt" 2>/dev/null || true

# SIGKILL, then a restart must clean up what the killed run left, and its own SIGTERM everything.
start_service "$out/service_kill.log"
kill -9 "$svc"
wait "$svc" 2>/dev/null || true
left_kill=$(new_segments)
start_service "$out/service_restart.log"
kill -TERM "$svc"
restart_rc=0
wait "$svc" || restart_rc=$?
sleep 1
left_restart=$(new_segments)
nodes_restart=$(nodes_left)
find "$root" -mindepth 1 -not -type d >"$out/root_left_after_restart.txt" 2>/dev/null || true
rm -rf "$root"

# Figures.
summary_a=$(grep -a '^summary' "$out/planner_a.log" | tail -n 1 || true)
lost_a=$(awk '{print $5}' <<<"$summary_a")
frames_a=$(awk '{print $3}' <<<"$summary_a")
lost_b=$(grep -a '^summary' "$out/planner_b.log" | awk '{s += $5} END {print s + 0}')
runs_b=$(grep -ac '^summary' "$out/planner_b.log" || true)
frames_b=$(grep -ac '^seq ' "$out/planner_b.log" || true)
last=$(grep -a "stopped after" "$out/service.log" | tail -n 1 || true)
last="${last#*: }"
last="${last%\"}"
# RSS after warm-up: the first sample at or after 5 minutes (1 minute for runs under 10 minutes).
warm=300
[ "$minutes" -lt 10 ] && warm=60
rss_warm=$(awk -F, -v w="$warm" 'NR > 1 && $1 >= w {print $2; exit}' "$out/soak.csv")
rss_end=$(awk -F, 'NR > 1 {r = $2} END {print r}' "$out/soak.csv")
rss_max=$(awk -F, 'NR > 1 && $2 > m {m = $2} END {print m}' "$out/soak.csv")
fds_first=$(awk -F, 'NR == 2 {print $4}' "$out/soak.csv")
fds_end=$(awk -F, 'NR > 1 {r = $4} END {print r}' "$out/soak.csv")
cpu_mean=$(awk -F, 'NR > 2 {s += $3; n++} END {if (n) printf "%.1f", s / n}' "$out/soak.csv")
[ "$svc_rc" -eq 0 ] || fail+=("the service exited with $svc_rc on SIGTERM")
[ "$restart_rc" -eq 0 ] || fail+=("the restarted service exited with $restart_rc on SIGTERM")
[ "${lost_a:-x}" = "0" ] || fail+=("planner A lost ${lost_a:-?} sequences (summary: ${summary_a:-none})")
[ "$stalled" -eq 0 ] || fail+=("the publisher published nothing for 5 s or more")
[ "$left_term" -eq 0 ] || fail+=("$left_term shared-memory segments left after SIGTERM")
[ "$left_restart" -eq 0 ] || fail+=("$left_restart shared-memory segments left after SIGKILL + restart + SIGTERM")
[ "$nodes_term" -eq 0 ] && [ "$nodes_restart" -eq 0 ] ||
    fail+=("iceoryx2 root not empty: $nodes_term entries after SIGTERM, $nodes_restart after the restart: $(sed "s|^$root/||" "$out/root_left_after_sigterm.txt" "$out/root_left_after_restart.txt" | sort -u | tr '\n' ' ')")
{
    echo "soak of $minutes min on $(uname -n), $(nproc) CPUs ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'))"
    echo "service at the end: $last"
    echo "rss_kib after warm-up (t=${warm} s) $rss_warm, at the end $rss_end, max $rss_max; growth $((rss_end - rss_warm)) KiB"
    echo "open fds first $fds_first, at the end $fds_end; mean CPU ${cpu_mean} % of one core"
    echo "planner A (keeps up): $frames_a grids, $lost_a lost"
    echo "planner B (200 ms per grid, $kills kills, $runs_b clean exits): $frames_b grids, $lost_b lost on its side"
    echo "reference swaps: $swaps"
    echo "new shm segments: after SIGTERM $left_term; after SIGKILL $left_kill (expected > 0), after restart + SIGTERM $left_restart"
    if [ ${#fail[@]} -eq 0 ]; then echo "result: pass"; else printf 'FAIL: %s\n' "${fail[@]}"; fi
} | tee "$out/summary.txt"
if python3 -c 'import matplotlib' 2>/dev/null; then
    python3 "$repo/deploy/soak_plot.py" "$out/soak.csv" "$out/soak.png" && echo "plot: $out/soak.png"
else
    echo "plot skipped: python3 with matplotlib not found (the CSV is $out/soak.csv)"
fi
trap - EXIT
cleanup
[ ${#fail[@]} -eq 0 ]
