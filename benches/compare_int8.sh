#!/usr/bin/env bash
# Int8 against int8 in one run (see compare_int8.py): OpenVINO NNCF int8, ONNX Runtime static int8
# and `mosts bench --precision int8`, beside OpenVINO fp32 and our fp32, on the authors' network.
# Installs openvino, nncf, onnx, onnxruntime, numpy and pillow from PyPI into a venv under target/ on
# first use, and calibrates the parity model with `mosts quantize` on the same photos.
# Usage: benches/compare_int8.sh [--threads N] [--iters N] [--rounds N] [--calibration-images N]
#                               [--kernels auto|avx512-vnni|avx512|avx2-vnni|avx2]
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
venv="$root/target/int8-venv"
if [[ ! -x "$venv/bin/python" ]] || ! "$venv/bin/python" -c "import openvino, nncf, onnx, onnxruntime, PIL" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet openvino nncf onnx onnxruntime numpy pillow
fi
shared="${MOSTS_SHARED:-}"
for cand in "$shared" "$root/../shared" /work/shared; do
    if [[ -n "$cand" && -f "$cand/reference/mosts_full.onnx" && -d "$cand/textures" ]]; then shared="$cand"; break; fi
done
if [[ ! -f "$shared/reference/mosts_full.onnx" || ! -d "$shared/textures" ]]; then
    echo "no shared/reference/mosts_full.onnx and shared/textures found (set MOSTS_SHARED)" >&2
    exit 1
fi
images=64
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    [[ "${args[$i]}" == "--calibration-images" ]] && images="${args[$((i + 1))]}"
done
(cd "$root" && cargo build --release --bin mosts)
mkdir -p "$root/target/int8-peers"
int8="$root/target/int8-peers/mosts_random.int8.safetensors"
"$root/target/release/mosts" quantize --model "$shared/reference/parity/mosts_random.safetensors" \
    --calibration "$shared/textures" --images "$images" --out "$int8"
exec "$venv/bin/python" "$root/benches/compare_int8.py" --mosts "$root/target/release/mosts" \
    --shared "$shared" --int8-model "$int8" --work "$root/target/int8-peers" "$@"
