#!/usr/bin/env bash
# Build every fuzz target and run each for SECONDS (default 60) or RUNS executions (environment
# FUZZ_RUNS, default unlimited), whichever comes first, then print executions and crashes per
# target. Needs the nightly toolchain and cargo-fuzz:
#   rustup toolchain install nightly && cargo install cargo-fuzz
#
#   fuzz/run.sh [SECONDS] [TARGET ...]
#   FUZZ_RUNS=10000000 fuzz/run.sh 3600          # the issue's campaign: 10 M executions or 1 h
#
# Seeds: fuzz/corpus/<target>/ (committed, small, read-only here) plus read-only seed folders from
# the project's fixtures. New inputs libFuzzer finds go to fuzz/target/corpus/<target>/ (kept
# between runs, never committed). The targets run from the binaries built at the start, so editing
# the sources during a long campaign does not change what runs. Crash inputs land in
# fuzz/artifacts/<target>/ (copy one to fuzz/regressions/<target>/ to make it a test of the normal
# suite: tests/fuzz_regressions.rs); a summary line per target is printed at the end.
set -euo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(cargo +nightly fuzz list)
fi
cargo +nightly fuzz build --release
bin_dir="target/$(rustc +nightly -vV | sed -n 's/^host: //p')/release"
runs_arg=()
if [ -n "${FUZZ_RUNS:-}" ]; then
    runs_arg=(-runs="$FUZZ_RUNS")
fi
summary=()
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t" "artifacts/$t" "target/corpus/$t"
    extra=()
    # Read-only seed folders besides the committed corpus: the project's own fixtures, and the
    # shared real frames where present.
    case "$t" in
        config_toml) extra=(../deploy) ;;
        pth_checkpoint) extra=(../fixtures/checkpoints) ;;
        npy) extra=(../fixtures/nn/lite0_hash ../fixtures/nn/mobilenetv2_hash) ;;
        # Small committed seeds only: with the shared 640x480 frames as seeds it ran 40 execs/s.
        color_image|depth_image) ;;
    esac
    log="artifacts/$t/run.log"
    # Crash inputs of earlier runs stay in artifacts/ (fixed ones are kept in regressions/):
    # count only the files this run writes.
    marker="artifacts/$t/.run-start"
    touch "$marker"
    set +e
    start=$(date +%s)
    "$bin_dir/$t" "target/corpus/$t" "corpus/$t" "${extra[@]}" \
        -artifact_prefix="artifacts/$t/" -max_total_time="$secs" "${runs_arg[@]}" \
        -rss_limit_mb=2048 -max_len=65536 -timeout=10 -print_final_stats=1 >"$log" 2>&1
    rc=$?
    set -e
    execs=$(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
    crashes=$(find "artifacts/$t" -maxdepth 1 -newer "$marker" \( -name 'crash-*' -o -name 'oom-*' -o -name 'timeout-*' \) | wc -l)
    summary+=("$(printf '%-22s %12s execs %6s s  %3s new crash/oom/timeout files  rc %s' "$t" "$execs" "$(($(date +%s) - start))" "$crashes" "$rc")")
    printf '%s\n' "${summary[-1]}"
done
printf '%s\n' "${summary[@]}"
