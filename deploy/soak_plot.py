#!/usr/bin/env python3
"""Plot deploy/soak.sh's CSV: soak_plot.py SOAK.csv OUT.png (needs matplotlib)."""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def column(rows, name):
    out = []
    for r in rows:
        try:
            out.append(float(r[name]))
        except (KeyError, ValueError):
            out.append(float("nan"))
    return out


def main():
    src, dst = sys.argv[1], sys.argv[2]
    with open(src, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        sys.exit(f"{src}: no samples")
    t = [v / 60.0 for v in column(rows, "t_s")]
    panels = [
        ("RSS (MiB)", [("rss", [v / 1024.0 for v in column(rows, "rss_kib")])]),
        ("CPU (% of one core)", [("service", column(rows, "cpu_pct"))]),
        ("frames/s", [("published fps", column(rows, "fps"))]),
        (
            "frames (cumulative)",
            [
                ("captured", column(rows, "frames_in")),
                ("published", column(rows, "published")),
            ],
        ),
        (
            "counters (cumulative)",
            [
                ("pipeline drops", column(rows, "drops")),
                ("rejected input", column(rows, "rejected")),
                ("fail-safe fallbacks", column(rows, "fallbacks")),
                ("planner B kills", column(rows, "planner_b_kills")),
                ("reference swaps", column(rows, "reference_swaps")),
            ],
        ),
        (
            "open fds / new shm segments",
            [("fds", column(rows, "fds")), ("shm segments", column(rows, "shm_segments"))],
        ),
        (
            "end-to-end latency (ms)",
            [("p50", column(rows, "e2e_p50_ms")), ("p99", column(rows, "e2e_p99_ms"))],
        ),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(10, 2.2 * len(panels)), sharex=True)
    for ax, (title, series) in zip(axes, panels):
        for label, ys in series:
            ax.plot(t, ys, label=label, linewidth=1.0)
        ax.set_ylabel(title, fontsize=8)
        ax.grid(alpha=0.3)
        if len(series) > 1:
            ax.legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("minutes")
    fig.suptitle(f"mosts soak: {src}", fontsize=9)
    fig.tight_layout()
    fig.savefig(dst, dpi=90)


if __name__ == "__main__":
    main()
