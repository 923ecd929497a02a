#!/usr/bin/env bash
# Build every fuzz target and run each for SECONDS (default 60), then print executions and
# crashes per target. Needs the nightly toolchain and cargo-fuzz:
#   rustup toolchain install nightly && cargo install cargo-fuzz
#
#   fuzz/run.sh [SECONDS] [TARGET ...]
#
# Seeds: fuzz/corpus/<target>/ (committed, small; new inputs libFuzzer finds are added there, keep
# only what is worth committing) plus read-only seed folders from the project's fixtures.
# Crash inputs land in fuzz/artifacts/<target>/; a summary line per target is printed at the end.
set -euo pipefail
cd "$(dirname "$0")"
secs="${1:-60}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(cargo +nightly fuzz list)
fi
cargo +nightly fuzz build --release
summary=()
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t" "artifacts/$t"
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
    set +e
    cargo +nightly fuzz run --release "$t" "corpus/$t" "${extra[@]}" -- \
        -max_total_time="$secs" -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 >"$log" 2>&1
    rc=$?
    set -e
    execs=$(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
    crashes=$(find "artifacts/$t" -maxdepth 1 -name 'crash-*' -o -maxdepth 1 -name 'oom-*' -o -maxdepth 1 -name 'timeout-*' | wc -l)
    summary+=("$(printf '%-22s %12s execs  %3s crash/oom/timeout files  rc %s' "$t" "$execs" "$crashes" "$rc")")
done
printf '%s\n' "${summary[@]}"
