#!/usr/bin/env python3
"""Time int8 against int8 on the same machine in the same run: OpenVINO's own int8 (NNCF
post-training quantisation of the reference ONNX export), ONNX Runtime's static int8 (QDQ,
per-channel weights) and `mosts bench --precision int8`, beside OpenVINO fp32 and our fp32, on the
authors' network (reference exports with random weights; `reference/parity/mosts_random.safetensors`
is the same network for our engine). Every engine is calibrated on the same photos (the first
--calibration-images real photos outside the held-out sets, 256 x 256, RGB / 255 as the exports
take them); ours with `mosts quantize` on the same list's folder.

Rounds alternate engines so all see the same machine load; the figure per engine and mode is the
median over rounds of each round's median. Speed only: random weights make accuracy meaningless
here (accuracy is measured with `mosts eval-real` / `eval-das --precision int8`).

Usage: compare_int8.py --mosts target/release/mosts --shared ../shared --int8-model M.int8.safetensors
       [--threads 1] [--iters 50] [--rounds 3] [--calibration-images 64]
"""
import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
import openvino as ov
import nncf
from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType,
                                      quantize_static)
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from calibration_list import calibration_photos  # noqa: E402


def time_ms(fn, iters: int):
    """(median, minimum) latency in ms after warm-up."""
    for _ in range(max(3, iters // 10)):
        fn()
    samples = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t) * 1e3)
    return statistics.median(samples), min(samples)


def load(path: Path) -> np.ndarray:
    img = Image.open(path).convert("RGB").resize((256, 256), Image.BILINEAR)
    return (np.asarray(img, dtype=np.float32) / 255.0).transpose(2, 0, 1)[None].copy()


def central_half(path: Path) -> np.ndarray:
    img = Image.open(path).convert("RGB")
    w, h = img.size
    img = img.crop(((w - w // 2) // 2, (h - h // 2) // 2, (w - w // 2) // 2 + w // 2,
                    (h - h // 2) // 2 + h // 2)).resize((256, 256), Image.BILINEAR)
    return (np.asarray(img, dtype=np.float32) / 255.0).transpose(2, 0, 1)[None].copy()


def feeds(photos, query_only: bool, rng):
    for p in photos:
        if query_only:
            yield {"query": load(p), "ref_embed": rng.standard_normal((1, 1024), dtype=np.float32)}
        else:
            yield {"query": load(p), "reference": central_half(p)}


class Reader(CalibrationDataReader):
    def __init__(self, items):
        self.items = iter(items)

    def get_next(self):
        return next(self.items, None)


def ort_session(path: Path, threads: int) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mosts", required=True)
    ap.add_argument("--shared", required=True)
    ap.add_argument("--int8-model", required=True,
                    help="mosts_random.safetensors calibrated by mosts quantize")
    ap.add_argument("--work", default="target/int8-peers", help="folder for the quantised ONNX")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--kernels", default="auto",
                    help="mosts kernel set (auto, avx512-vnni, avx512, avx2-vnni, avx2); the peers "
                         "always use what the CPU has")
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calibration-images", type=int, default=64)
    args = ap.parse_args()

    shared = Path(args.shared)
    ref = shared / "reference"
    fp32_model = ref / "parity" / "mosts_random.safetensors"
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    photos = calibration_photos(shared / "textures", args.calibration_images)
    rng = np.random.default_rng(0)

    core = ov.Core()
    cfg = {"INFERENCE_NUM_THREADS": args.threads, "NUM_STREAMS": 1,
           "PERFORMANCE_HINT": "LATENCY", "INFERENCE_PRECISION_HINT": "f32"}
    engines = {}
    for mode, onnx in (("siamese", ref / "mosts_full.onnx"), ("query_only", ref / "mosts_query.onnx")):
        qo = mode == "query_only"
        # OpenVINO fp32 and NNCF int8.
        m = core.read_model(str(onnx))
        engines[("ov_fp32", mode)] = core.compile_model(m, "CPU", cfg)
        data = list(feeds(photos, qo, rng))
        q = nncf.quantize(core.read_model(str(onnx)), nncf.Dataset(data),
                          subset_size=len(data))
        engines[("ov_int8", mode)] = core.compile_model(q, "CPU", cfg)
        # ONNX Runtime static int8 (QDQ, per-channel weights, u8 activations).
        out = work / f"{onnx.stem}.ort_int8.onnx"
        if not out.exists():
            quantize_static(str(onnx), str(out), Reader(list(feeds(photos, qo, rng))),
                            quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
        engines[("ort_int8", mode)] = ort_session(out, args.threads)
    inputs = {
        "siamese": {"query": rng.random((1, 3, 256, 256), dtype=np.float32),
                    "reference": rng.random((1, 3, 256, 256), dtype=np.float32)},
        "query_only": {"query": rng.random((1, 3, 256, 256), dtype=np.float32),
                       "ref_embed": rng.standard_normal((1, 1024), dtype=np.float32)},
    }

    def run_peer(name, mode):
        e = engines[(name, mode)]
        x = inputs[mode]
        if name.startswith("ov"):
            req = e.create_infer_request()
            return time_ms(lambda: req.infer(x), args.iters)
        return time_ms(lambda: e.run(None, x), args.iters)

    def run_ours(model, precision):
        out = subprocess.run(
            [args.mosts, "bench", "--model", str(model), "--threads", str(args.threads),
             "--iters", str(args.iters), "--precision", precision, "--kernels", args.kernels,
             "--json"],
            check=True, capture_output=True, text=True).stdout
        return json.loads(out.strip().splitlines()[-1])

    names = ["mosts_fp32", "mosts_int8", "ov_fp32", "ov_int8", "ort_int8"]
    rounds = {(n, m): [] for n in names for m in ("siamese", "query_only")}
    kernels = "?"
    for rnd in range(args.rounds):
        for n in names:
            if n.startswith("mosts"):
                j = run_ours(fp32_model if n == "mosts_fp32" else args.int8_model, n[6:])
                kernels = j["kernels"]
                for m in ("siamese", "query_only"):
                    rounds[(n, m)].append((j[m]["median_ms"], j[m]["min_ms"]))
            else:
                for m in ("siamese", "query_only"):
                    rounds[(n, m)].append(run_peer(n, m))
        print(f"round {rnd + 1}: " + ", ".join(
            f"{n} {rounds[(n, 'query_only')][-1][0]:.2f}" for n in names) + " ms query-only median",
            file=sys.stderr)
    # Median over rounds of each round's median, and the fastest single forward of all rounds
    # (on a shared VM the minimum is the figure least disturbed by other tenants).
    med = {k: statistics.median(x[0] for x in v) for k, v in rounds.items()}
    best = {k: min(x[1] for x in v) for k, v in rounds.items()}
    print(f"openvino {ov.__version__}, nncf {nncf.__version__}, onnxruntime {ort.__version__}, "
          f"mosts kernels {kernels}, threads {args.threads}, {args.iters} iterations x "
          f"{args.rounds} rounds (median of round medians), {len(photos)} calibration photos")
    print(f"{'ms':<20}" + "".join(f"{n:>12}" for n in names) + f"{'int8/fp32':>11}{'vs OV int8':>11}")
    result = {"threads": args.threads, "kernels": kernels, "openvino": ov.__version__,
              "onnxruntime": ort.__version__}
    for stat, table in (("median", med), ("min", best)):
        for m in ("siamese", "query_only"):
            row = "".join(f"{table[(n, m)]:>12.2f}" for n in names)
            own = table[("mosts_fp32", m)] / table[("mosts_int8", m)]
            vs_ov = table[("ov_int8", m)] / table[("mosts_int8", m)]
            print(f"{m + ' ' + stat:<20}{row}{own:>10.2f}x{vs_ov:>10.2f}x")
            result[f"{m}_{stat}"] = {n: table[(n, m)] for n in names}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
