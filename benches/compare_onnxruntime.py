#!/usr/bin/env python3
"""Time ONNX Runtime on the reference ONNX exports of MOSTS (random weights, same network) and our
engine (`mosts bench --json`) in the same run, same thread count, and print the ratios.

Rounds alternate (ORT, mosts, ORT, mosts, ...) so both see the same machine load; the reported
figure per engine and mode is the median over rounds of each round's median.

Usage: compare_onnxruntime.py --mosts target/release/mosts --shared ../shared [--threads 1]
       [--iters 100] [--rounds 3]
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


def session(path: Path, threads: int) -> ort.InferenceSession:
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def time_ms(fn, iters: int) -> float:
    for _ in range(max(3, iters // 10)):
        fn()
    samples = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t) * 1e3)
    return statistics.median(samples)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mosts", required=True, help="path to the mosts binary (release build)")
    ap.add_argument("--shared", required=True, help="the shared folder holding reference/*.onnx")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--kernels", default="auto")
    ap.add_argument("--gemm", default="kernels")
    args = ap.parse_args()

    ref = Path(args.shared) / "reference"
    model = ref / "parity" / "mosts_random.safetensors"
    full = session(ref / "mosts_full.onnx", args.threads)
    query_only = session(ref / "mosts_query.onnx", args.threads)
    rng = np.random.default_rng(0)
    q = rng.random((1, 3, 256, 256), dtype=np.float32)
    r = rng.random((1, 3, 256, 256), dtype=np.float32)
    e = rng.standard_normal((1, 1024), dtype=np.float32)
    ort_rounds = {"siamese": [], "query_only": []}
    ours_rounds = {"siamese": [], "query_only": [], "backbone": []}
    kernels = "?"
    for rnd in range(args.rounds):
        ort_rounds["siamese"].append(time_ms(lambda: full.run(None, {"query": q, "reference": r}), args.iters))
        ort_rounds["query_only"].append(
            time_ms(lambda: query_only.run(None, {"query": q, "ref_embed": e}), args.iters)
        )
        out = subprocess.run(
            [args.mosts, "bench", "--model", str(model), "--threads", str(args.threads), "--iters",
             str(args.iters), "--kernels", args.kernels, "--gemm", args.gemm, "--json"],
            check=True, capture_output=True, text=True,
        ).stdout
        j = json.loads(out.strip().splitlines()[-1])
        kernels = j["kernels"]
        for k in ours_rounds:
            ours_rounds[k].append(j[k]["median_ms"])
        print(f"round {rnd + 1}: ORT siamese {ort_rounds['siamese'][-1]:.2f} ms, query-only "
              f"{ort_rounds['query_only'][-1]:.2f} ms; mosts siamese {ours_rounds['siamese'][-1]:.2f} ms, "
              f"query-only {ours_rounds['query_only'][-1]:.2f} ms, backbone {ours_rounds['backbone'][-1]:.2f} ms",
              file=sys.stderr)
    med = lambda xs: statistics.median(xs)
    print(f"onnxruntime {ort.__version__}, mosts kernels {kernels}, threads {args.threads}, "
          f"{args.iters} iterations x {args.rounds} rounds (median of round medians)")
    print(f"{'mode':<12}{'ORT ms':>10}{'mosts ms':>10}{'speed-up':>10}")
    result = {"threads": args.threads, "kernels": kernels, "onnxruntime": ort.__version__}
    for k in ("siamese", "query_only"):
        o, m = med(ort_rounds[k]), med(ours_rounds[k])
        print(f"{k:<12}{o:>10.2f}{m:>10.2f}{o / m:>9.2f}x")
        result[k] = {"ort_ms": o, "mosts_ms": m, "speedup": o / m}
    print(f"{'backbone':<12}{'-':>10}{med(ours_rounds['backbone']):>10.2f}")
    result["backbone"] = {"mosts_ms": med(ours_rounds["backbone"])}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
