"""``ctrack bench [SEQ] --trackers ct,ct-kalman,mil``: tracker speed, as ratios to ``mil`` in the same run.

For each tracker: fps as the median of ``--runs`` runs, with decoding excluded (frames decoded once
beforehand, only ``init``/``step`` timed by ``tracker.types.run_sequence``) and included (decode +
track, wall time), and the ratio of the decoding-excluded fps to ``mil``'s. ``--sweep`` adds how
CT's time grows with the search radius (25, 50, 100 px) and with the number of features M (50,
100, 200). Absolute fps depend on the machine and its load; the ratio to ``mil`` is what travels.

Without a sequence argument the speed probe is used: 640×480 frames with an 80×80 textured target
drifting 2 px/frame, rendered in memory (the issue's speed-target setting). OpenCV runs with
``--threads`` threads (default 1); pin the process to one core with ``--cpu`` or ``taskset -c 0``.
Each decoding-excluded figure is also given by process CPU time, which a loaded machine disturbs less.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.commands.table import _parse_assignments
from app.running import FrameCache, _progress, load_params, open_sequence_arg, track
from sessions.frames import GroundTruth, Sequence
from tracker import registry
from tracker.params import replace_path, to_dict

SWEEP_RADII = (25.0, 50.0, 100.0)
SWEEP_FEATURES = (50, 100, 200)
# Where each CT-family tracker keeps γ and M in its params (a sweep point is a replace_path on these).
_SWEEP_FIELDS = {
    "ct": ("search_radius_px", "n_features"),
    "ct-kalman": ("ct.search_radius_px", "ct.n_features"),
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="tracker fps (decoding excluded/included) and the ratio to mil",
                       description="Tracker speed: fps with decoding excluded and included, the median of --runs "
                       "runs, as ratios to mil measured in the same run (absolute fps depend on the machine's load). "
                       "--sweep adds CT's cost against search radius and feature count.")
    p.add_argument("sequence", nargs="?", default=None, metavar="SEQ_DIR",
                   help="dataset folder or synth:NAME[:SEED] (default: the 640×480 speed probe)")
    p.add_argument("--scenario", default=None, help="synthetic scenario name (same as SEQ_DIR synth:NAME)")
    p.add_argument("--trackers", default="ct,ct-kalman,mil", help="comma-separated tracker names")
    p.add_argument("--runs", type=int, default=5, help="runs per measurement; the median is reported")
    p.add_argument("--frames", type=int, default=100, help="frames per run (from the first GT box)")
    p.add_argument("--sweep", action="store_true", help="also sweep search radius and M for ct/ct-kalman")
    p.add_argument("--preset", action="append", default=[], metavar="TRACKER=PRESET",
                   help="parameter preset of one tracker (repeatable; default: each tracker's 'default')")
    p.add_argument("--params", action="append", default=[], metavar="TRACKER=PARAMS.json",
                   help="a parameter file overriding the tracker's preset, as in ctrack table/track")
    p.add_argument("--threads", type=int, default=1, help="OpenCV threads (cv2.setNumThreads)")
    p.add_argument("--cpu", type=int, default=None, help="pin this process to one CPU (like taskset -c N)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.set_defaults(run=run)


class SpeedProbe(Sequence):
    """The speed-target setting in memory: 640×480 BGR, an 80×80 textured target drifting 2 px/frame."""

    format = "probe"

    def __init__(self, frames: int, width: int = 640, height: int = 480, target: int = 80) -> None:
        super().__init__(Path("<speed-probe>"), name="speed-probe")
        self._n, self._w, self._h, self._t = frames, width, height, target
        rng = np.random.default_rng(0)
        small = rng.integers(40, 200, (height // 8, width // 8, 3), dtype=np.uint8)
        self._background = cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)
        blocks = rng.choice(np.array([0, 255], dtype=np.uint8), (target // 10, target // 10, 3))
        self._texture = cv2.resize(blocks, (target, target), interpolation=cv2.INTER_NEAREST)

    def __len__(self) -> int:
        return self._n

    def _xy(self, i: int) -> tuple[int, int]:
        # Back and forth along a diagonal so any frame count stays inside the image.
        span_x, span_y = self._w - self._t - 20, self._h - self._t - 20
        s = (2 * i) % (2 * span_x)
        x = 10 + (s if s < span_x else 2 * span_x - s)
        return x, 10 + (x - 10) * span_y // span_x

    @cached_property
    def ground_truth(self) -> list[GroundTruth]:
        return [GroundTruth.box(*self._xy(i), self._t, self._t) for i in range(self._n)]

    def load_colour(self, index: int) -> np.ndarray:
        frame = self._background.copy()
        x, y = self._xy(index)
        frame[y : y + self._t, x : x + self._t] = self._texture
        return frame


@dataclass(frozen=True)
class SpeedRow:
    """One measurement: a tracker (with a parameter override) on the bench sequence."""

    tracker: str
    setting: str  # "" for the preset, else e.g. "search_radius_px=50"
    fps_excl: float  # median over runs, decoding excluded
    fps_incl: float | None  # median over runs, decoding included (None in sweeps)
    cpu_fps_excl: float  # median over runs, decoding excluded, by process CPU time (load-independent)
    runs_fps_excl: tuple[float, ...]
    ratio_to_mil: float | None  # fps_excl / mil's fps_excl in this run


def _time_runs(seq: Sequence, cache: FrameCache, name: str, params: Any, runs: int) -> tuple[list[float], list[float]]:
    """Decoding-excluded fps of ``runs`` identical runs (seed 0), after one untimed warm-up.

    Returns (wall-clock fps of init/step, CPU-time fps of the whole run). On a shared machine the
    CPU-time figure is the steadier one: it does not count the time other processes held the core.
    """
    frames = cache.load()
    track(seq, name, params, seed=0, frames=frames[: min(3, len(frames))], start=cache.start)  # JIT/cache load
    wall, cpu = [], []
    for _ in range(runs):
        c0 = time.process_time()
        outcome = track(seq, name, params, seed=0, frames=cache, start=cache.start)
        cpu.append(len(outcome.records) / max(time.process_time() - c0, 1e-9))
        wall.append(outcome.stats.fps)
    return wall, cpu


def _time_with_decoding(seq: Sequence, start: int, stop: int, name: str, params: Any, runs: int) -> list[float]:
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        source = ((seq.load_colour(i), seq.load_depth(i)) for i in range(start, stop))
        outcome = track(seq, name, params, seed=0, frames=source, start=start)
        out.append(len(outcome.records) / (time.perf_counter() - t0))
    return out


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """All measurements as a JSON-ready dict (what ``--json`` prints)."""
    if args.runs < 1:
        raise ValueError(f"--runs: expected >= 1, got {args.runs}")
    if args.frames < 2:
        raise ValueError(f"--frames: expected >= 2, got {args.frames}")
    trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
    for t in trackers:
        registry.get(t)
    presets = _parse_assignments(args.preset, "preset")
    params_files = _parse_assignments(args.params, "params")
    for name in [*presets, *params_files]:
        if name not in trackers:
            raise ValueError(f"--preset/--params: {name!r} is not in --trackers ({', '.join(trackers)})")
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    cv2.setNumThreads(args.threads)
    if args.sequence and args.scenario:
        raise ValueError("give either SEQ_DIR or --scenario, not both")
    if args.scenario:
        seq = open_sequence_arg(f"synth:{args.scenario}", frames=args.frames)
    elif args.sequence:
        seq = open_sequence_arg(args.sequence, frames=args.frames)
    else:
        seq = SpeedProbe(args.frames)
    start, _ = seq.first_box()
    stop = min(len(seq), start + args.frames)
    cache = FrameCache(seq, start=start, stop=stop, max_bytes=None)  # every frame decoded first: timing excludes decoding
    cache.load(progress=True)

    rows: list[SpeedRow] = []
    base: dict[str, Any] = {
        t: load_params(t, Path(params_files[t]) if t in params_files else None, presets.get(t, "default")) for t in trackers
    }
    # (tracker, setting, params): the preset rows first, then the sweeps. Progress advances between
    # measurements only, so it never runs inside a timed loop.
    jobs: list[tuple[str, str, Any]] = [(t, "", base[t]) for t in trackers]
    if args.sweep:
        for t in (t for t in trackers if t in _SWEEP_FIELDS):
            radius_field, m_field = _SWEEP_FIELDS[t]
            points = [(radius_field, r) for r in SWEEP_RADII] + [(m_field, m) for m in SWEEP_FEATURES]
            jobs += [(t, f"{f}={v:g}", replace_path(base[t], f, v)) for f, v in points]
    for t, setting, p in _progress(jobs, desc="bench"):
        excl, cpu = _time_runs(seq, cache, t, p, args.runs)
        incl = None if setting else statistics.median(_time_with_decoding(seq, start, stop, t, p, args.runs))
        rows.append(SpeedRow(t, setting, statistics.median(excl), incl, statistics.median(cpu), tuple(excl), None))
    mil = next((r.fps_excl for r in rows if r.tracker == "mil" and r.setting == ""), None)
    if mil:
        rows = [SpeedRow(**{**asdict(r), "ratio_to_mil": r.fps_excl / mil}) for r in rows]
    w, h = seq.image_size
    return {
        "sequence": seq.name,
        "image_wh": [w, h],
        "frames": stop - start,
        "runs": args.runs,
        "cv2_threads": args.threads,
        "cpus": sorted(os.sched_getaffinity(0)),
        # What each tracker's base row ran with: its preset, then the parameter file over it if given.
        "presets": {t: presets.get(t, "default") for t in trackers},
        "params_files": {t: params_files[t] for t in trackers if t in params_files},
        "params": {t: to_dict(base[t]) for t in trackers},
        "rows": [asdict(r) for r in rows],
    }


def render(result: dict[str, Any]) -> str:
    w, h = result["image_wh"]
    lines = [
        f"bench on {result['sequence']} ({w}×{h}, {result['frames']} frames, {_runs_said(result['runs'])}, "
        f"cv2 threads {result['cv2_threads']}, cpus {result['cpus']})",
        f"{'tracker':<10} {'setting':<28} {'fps (no decode)':>16} {'fps (decode)':>13} {'× mil':>7} "
        f"{'CPU-time fps':>13} {'× mil':>7}",
    ]
    mil_cpu = next((r["cpu_fps_excl"] for r in result["rows"] if r["tracker"] == "mil" and not r["setting"]), None)
    for r in result["rows"]:
        t = r["tracker"]
        base = f"({result['presets'][t]}" + (f" + {Path(result['params_files'][t]).name})" if t in result["params_files"] else ")")
        incl = "" if r["fps_incl"] is None else f"{r['fps_incl']:.1f}"
        ratio = "" if r["ratio_to_mil"] is None else f"{r['ratio_to_mil']:.1f}"
        cpu_ratio = "" if not mil_cpu else f"{r['cpu_fps_excl'] / mil_cpu:.1f}"
        lines.append(f"{r['tracker']:<10} {r['setting'] or base:<28} {r['fps_excl']:>16.1f} {incl:>13} {ratio:>7} "
                     f"{r['cpu_fps_excl']:>13.1f} {cpu_ratio:>7}")
    if not any(r["tracker"] == "mil" for r in result["rows"]):
        lines.append("(no mil in --trackers: no ratios)")
    return "\n".join(lines)


def _runs_said(runs: int) -> str:
    return "one run (no median)" if runs == 1 else f"median of {runs} runs"


def run(args: argparse.Namespace) -> int:
    result = measure(args)
    print(json.dumps(result) if args.json else render(result))
    return 0
