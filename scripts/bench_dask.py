"""Benchmark of the Dask job engine (issue #17): speed-up of 2 workers over 1, and the overhead per job.

    nice -n 10 .venv/bin/python scripts/bench_dask.py [--reps 3] [--seeds 4] [--tracker T] [SEQ_DIR|synth:... ...]

1. Speed-up: ``ctrack table --trackers ct SEQS --seeds K --workers N`` (4 short OTB sequences × 6 seeds = 24 jobs by
   default), N = 1 and 2 interleaved ``--reps`` times; the time is the engine's own "jobs finished in" line
   (cluster start-up excluded, the workers' decoding included). The ratio is taken within each rep.
2. Overhead: 200 jobs of the ``static`` tracker (no tracking work) on one short sequence, 1 worker: wall time
   minus the jobs' own time, per job — what Dask adds (submit, schedule, ship the record back).
The load average is printed with each figure: the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OTB = Path(os.environ.get("CTRACK_SHARED", ROOT.parent / "shared")) / "data" / "sequences"
NAMES = ("Couple", "Deer", "Crossing", "Football1")  # the short ones: 412 frames per seed
FINISHED = re.compile(r"(\d+) jobs finished in ([\d.]+) s on (\d+) workers? \(([\d.]+) s of job time\)")


def load() -> str:
    return "load %.1f %.1f %.1f" % os.getloadavg()


def table_time(seqs: list[str], seeds: int, workers: int, tracker: str = "ct") -> tuple[int, float, float]:
    argv = [str(Path(sys.executable).parent / "ctrack"), "table", "--trackers", tracker, *seqs, "--seeds", str(seeds),
            "--workers", str(workers), "--verbose"]
    out = subprocess.run(argv, capture_output=True, text=True, check=True)
    m = FINISHED.search(out.stderr)
    if m is None:
        raise RuntimeError(out.stderr)
    return int(m.group(1)), float(m.group(2)), float(m.group(4))


def overhead(seq: str, n_jobs: int) -> tuple[float, float]:
    from app.jobs.engine import Engine
    from app.jobs.work import Job, SequenceRef
    from tracker import registry
    from tracker.params import to_dict

    params = to_dict(registry.get("static").default_params())
    ref = SequenceRef(Path(seq).name, seq)
    with Engine(workers=1, verbose=False) as eng:
        list(eng.stream([Job(ref, "static", params, 0, keep_frames=False)]))  # decode once, warm the worker
        jobs = [Job(ref, "static", params, 0, {"i": i}, keep_frames=False) for i in range(n_jobs)]
        t0 = time.perf_counter()
        work = sum(d.record.job_s for d in eng.stream(jobs))
        wall = time.perf_counter() - t0
    return (wall - work) / n_jobs * 1000, wall / n_jobs * 1000


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sequences", nargs="*", default=[str(OTB / n) for n in NAMES])
    p.add_argument("--reps", type=int, default=3, help="interleaved speed-up reps (0: overhead only)")
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--tracker", default="ct", help="the tracker of the speed-up table (default ct)")
    p.add_argument("--overhead-jobs", type=int, default=200)
    args = p.parse_args()
    ratios = []
    for rep in range(args.reps):
        times = {}
        for workers in (1, 2) if rep % 2 == 0 else (2, 1):
            before = load()
            n, wall, work = table_time(args.sequences, args.seeds, workers, args.tracker)
            times[workers] = wall
            print(f"rep {rep}: {n} jobs, {workers} worker(s): {wall:.1f} s wall, {work:.1f} s job time  [{before}]",
                  flush=True)
        ratios.append(times[1] / times[2])
        print(f"rep {rep}: speed-up 2 vs 1 worker = {ratios[-1]:.2f}×", flush=True)
    if ratios:
        print(f"speed-up: median {statistics.median(ratios):.2f}× over {len(ratios)} interleaved reps "
              f"({', '.join(f'{r:.2f}' for r in ratios)})")
    before = load()
    per_job, wall = overhead(args.sequences[-1], args.overhead_jobs)
    print(f"overhead: {per_job:.1f} ms per job beyond the job's own time ({wall:.1f} ms wall per job, "
          f"{args.overhead_jobs} static jobs, 1 worker)  [{before}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
