#!/usr/bin/env bash
# Interleaved rounds of `mosts bench` over kernel sets and precisions, one line per run:
#   ROUND THREADS KERNELS PRECISION query_only MEDIAN/MIN siamese MEDIAN/MIN backbone MEDIAN/MIN (ms)
# then the median of the round medians and the minimum of the round minima per configuration.
# Usage: benches/kernel_sets.sh [--rounds N] [--threads N] [--iters N] [--model M] [K:P ...]
#   K:P   kernel set and precision, e.g. avx2:fp32 avx2-vnni:int8 (default: every set this CPU
#         has, fp32 on the sets without VNNI, int8 on all)
# Builds the release binary unless MOSTS names one.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
rounds=5 threads=1 iters=30 model=() cfgs=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --rounds) rounds="$2"; shift 2 ;;
        --threads) threads="$2"; shift 2 ;;
        --iters) iters="$2"; shift 2 ;;
        --model) model=(--model "$2"); shift 2 ;;
        -h|--help) sed -n '2,8p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *:*) cfgs+=("$1"); shift ;;
        *) echo "kernel_sets: unknown argument '$1' (see --help)" >&2; exit 2 ;;
    esac
done
mosts="${MOSTS:-}"
if [[ -z "$mosts" ]]; then
    (cd "$root" && cargo build --release --bin mosts --quiet)
    mosts="$root/target/release/mosts"
fi
if [[ ${#cfgs[@]} -eq 0 ]]; then
    flags=" $(grep -m1 '^flags' /proc/cpuinfo 2>/dev/null || true) "
    has() { [[ "$flags" == *" $1 "* ]]; }
    if has avx2 && has fma; then
        cfgs+=(avx2:fp32 avx2:int8)
        has avx_vnni && cfgs+=(avx2-vnni:int8)
        if has avx512f; then
            cfgs+=(avx512:fp32 avx512:int8)
            has avx512_vnni && cfgs+=(avx512-vnni:int8)
        fi
    else
        cfgs+=(scalar:fp32 scalar:int8)
    fi
fi
log="$(mktemp)"
trap 'rm -f "$log"' EXIT
for r in $(seq 1 "$rounds"); do
    for c in "${cfgs[@]}"; do
        k="${c%%:*}" p="${c##*:}"
        js="$("$mosts" bench "${model[@]}" --threads "$threads" --iters "$iters" --kernels "$k" \
            --precision "$p" --json 2>/dev/null | tail -n1)"
        python3 -c '
import json, sys
r, t, k, p, js = sys.argv[1:6]
d = json.loads(js)
print(r, t, k, p, " ".join("%s %.2f/%.2f" % (n, d[n]["median_ms"], d[n]["min_ms"])
                           for n in ("query_only", "siamese", "backbone")))' \
            "$r" "$threads" "$k" "$p" "$js" | tee -a "$log"
    done
done
python3 - "$log" <<'PY'
import collections, statistics, sys
runs = collections.defaultdict(lambda: collections.defaultdict(list))
for line in open(sys.argv[1]):
    f = line.split()
    for i in (4, 6, 8):
        med, mn = map(float, f[i + 1].split("/"))
        runs[(f[2], f[3])][f[i]].append((med, mn))
print("median of round medians (minimum of round minima), ms")
for (k, p), v in runs.items():
    print(f"{k:<12} {p:<5} " + "  ".join(
        f"{n} {statistics.median(x[0] for x in l):.2f} ({min(x[1] for x in l):.2f})"
        for n, l in v.items()))
PY
