"""Time ``ctrack report``'s work beyond the runs (issue #20 target: 3 trackers × 6 sequences in ≤ 10 s).

Builds 3 trackers × 6 sequences × SEEDS runs of FRAMES frames in memory (boxes jittered around a moving
GT; one tracker carries rgbd-style feedback rows and modes, so its strips are drawn), then times scoring,
the HTML (every figure rendered and embedded) and, as the same-run baseline, one success plot alone.

    python scripts/bench_report.py [--frames 300] [--seeds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.report.curves import evaluate_records
from app.report.html import render_html
from app.report.plots import figure_bytes, success_figure
from app.report.records import ResultsRecord, RunTrace
from sessions.frames import GroundTruth
from tracker.types import BoxXYWH


def synthetic_records(frames: int, seeds: int) -> list[ResultsRecord]:
    rng = np.random.default_rng(0)
    records = []
    for s in range(6):
        gt = tuple(GroundTruth.box(100 + 2 * i, 80 + i, 40, 60) for i in range(frames))
        for name, noise in (("rgbd", 3.0), ("ct-kalman", 6.0), ("ct", 10.0)):
            runs = []
            for seed in range(seeds):
                boxes = [BoxXYWH(g.box_xywh.x + rng.normal(0, noise), g.box_xywh.y + rng.normal(0, noise), 40, 60)
                         for g in gt]
                feedback = name == "rgbd"
                runs.append(RunTrace(seed, 50.0, tuple(boxes), tuple(rng.normal(0, 1, frames)),
                                     tuple(int(v) for v in rng.integers(1, 19, frames)) if feedback else None,
                                     tuple(str(v) for v in rng.choice(["tracking", "lost", "recovering"], frames))
                                     if feedback else None))
            records.append(ResultsRecord(f"seq{s}", name, gt, tuple(runs), params={"x": 1}, command="bench"))
    return records


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    records = synthetic_records(args.frames, args.seeds)
    t0 = time.perf_counter()
    ev = evaluate_records(records)
    t1 = time.perf_counter()
    html = render_html(ev)
    t2 = time.perf_counter()
    figure_bytes(success_figure(ev.overall, ev.names, "baseline"))
    t3 = time.perf_counter()
    print(f"3 trackers x 6 sequences x {args.seeds} seeds x {args.frames} frames: scoring {t1 - t0:.2f} s, "
          f"HTML {t2 - t1:.2f} s ({len(html) / 1e6:.1f} MB), total {t2 - t0:.2f} s; one success plot {t3 - t2:.2f} s "
          f"(report = {(t2 - t0) / (t3 - t2):.0f} plots)")


if __name__ == "__main__":
    main()
