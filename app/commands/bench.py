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

Runs are interleaved: each of the ``--runs`` rounds runs every measurement once, so a change in the
machine's load hits all of them alike; the load average before and after is in the result.
Decoding included: frames decoded by threads ahead of the tracker (``app.running.Prefetch``, what
``ctrack track`` does: ``decode_workers`` of them, two for files on two cores), as
``fps_incl_one_decoder`` by one such thread, as ``fps_incl_serial`` decoded in line before each
step (the old way), and as ``fps_incl_no_cache`` with the readers' disk cache of decoded images off
(``sessions.readers._decoded``: the bench's first decoding fills it, so the other three read it, as a
sequence's second and later runs do). On a machine whose cores are busy with other work the threads have
no core to run on and the four come out alike.

``--baseline-cmd "PROGRAM {list} {box}"`` adds an external tracker measured in the same rounds: the
bench's frames are written once as lossless PNGs, ``{list}`` is a file naming them one per line and
``{box}`` the initial box as four integers ``x y w h``; the program prints a JSON line with ``fps``
(and, optionally, ``cpu_seconds`` and ``frames``). ``scripts/build_ct_cpp.sh`` builds the authors' C++
CT with such a driver, and every row then has ``ratio_to_baseline``.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import statistics
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.commands.table import _parse_assignments
from app.running import FrameCache, Prefetch, _progress, decode_workers, load_params, open_sequence_arg, track
from sessions.frames import GroundTruth, Sequence
from sessions.readers import _decoded as decoded_images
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
    p.add_argument("--baseline-cmd", default=None, metavar="CMD",
                   help="an external tracker timed in the same rounds: CMD with {list} (file of frame PNG paths) and "
                   "{box} (x y w h); it prints a JSON line with fps (and cpu_seconds). See scripts/build_ct_cpp.sh")
    p.add_argument("--baseline-name", default="ct-cpp", help="the baseline's row name (default ct-cpp)")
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
    fps_incl_serial: float | None = None  # median over runs, decoded in line before each step (no decoder thread)
    ratio_to_baseline: float | None = None  # fps_excl / the --baseline-cmd row's fps_excl in this run
    fps_incl_one_decoder: float | None = None  # median over runs, decoded by one thread ahead (Prefetch workers=1)
    # fps_incl with the readers' disk cache of decoded images off (sessions.readers._decoded): what a
    # sequence's first run gets; fps_incl reads the images the bench's first decoding left there.
    fps_incl_no_cache: float | None = None


def _warm_up(seq: Sequence, cache: FrameCache, name: str, params: Any) -> None:
    """One short untimed run: numba's kernels loaded from the cache (or compiled) before any timing."""
    frames = cache.load()
    track(seq, name, params, seed=0, frames=frames[: min(3, len(frames))], start=cache.start)


def _time_excl(seq: Sequence, cache: FrameCache, name: str, params: Any) -> tuple[float, float]:
    """Decoding-excluded fps of one run (seed 0) over the decoded frames: (wall-clock fps of init/step,
    CPU-time fps of the whole run). On a shared machine the CPU-time figure is the steadier one: it
    does not count the time other processes held the core."""
    c0 = time.process_time()
    outcome = track(seq, name, params, seed=0, frames=cache, start=cache.start)
    return outcome.stats.fps, len(outcome.records) / max(time.process_time() - c0, 1e-9)


def _time_incl(seq: Sequence, start: int, stop: int, name: str, params: Any, threaded: bool,
               workers: int | None = None, disk_cache: bool = True) -> float:
    """Decoding-included fps of one run: wall time from the first decode to the last step; ``threaded``:
    decoded by ``workers`` Prefetch threads (default: as ``ctrack track`` decodes), else in line;
    ``disk_cache`` False: every image decoded from its file (the readers' cache of decoded images off)."""
    if not disk_cache:
        with decoded_images.disabled():
            return _time_incl(seq, start, stop, name, params, threaded, workers)
    t0 = time.perf_counter()
    if threaded:
        source: Any = Prefetch(seq, start, stop, workers=workers)
    else:
        source = ((seq.load_colour(i), seq.load_depth(i)) for i in range(start, stop))
    outcome = track(seq, name, params, seed=0, frames=source, start=start)
    return len(outcome.records) / (time.perf_counter() - t0)


class Baseline:
    """An external tracker (``--baseline-cmd``) on the bench's frames, written once as PNGs."""

    def __init__(self, cmd: str, cache: FrameCache, box: Any, folder: Path) -> None:
        frames = cache.load()
        paths = []
        for k, (colour, _) in enumerate(frames):
            path = folder / f"{k:06d}.png"
            if not cv2.imwrite(str(path), colour):
                raise ValueError(f"--baseline-cmd: cannot write {path}")
            paths.append(str(path))
        listing = folder / "frames.txt"
        listing.write_text("\n".join(paths) + "\n")
        x, y, w, h = (int(round(v)) for v in box)
        try:
            self.argv = [a.format(list=listing, box=f"{x} {y} {w} {h}") for a in shlex.split(cmd)]
        except (KeyError, IndexError, ValueError) as err:
            raise ValueError(f"--baseline-cmd: bad command {cmd!r} ({err}); "
                             "placeholders are {list} and {box}") from None
        # "{box}" is one argument after format(); a program wants four.
        self.argv = [part for a in self.argv for part in (a.split() if a == f"{x} {y} {w} {h}" else [a])]
        self.frames = len(frames)

    def run(self) -> tuple[float, float]:
        """(fps, CPU-time fps) of one run, as the program reports them."""
        try:
            done = subprocess.run(self.argv, capture_output=True, text=True, timeout=600)
        except FileNotFoundError:
            raise ValueError(f"--baseline-cmd: program not found: {self.argv[0]}") from None
        if done.returncode != 0:
            said = (done.stderr.strip().splitlines() or ["no message"])[-1]
            raise ValueError(f"--baseline-cmd: {self.argv[0]} exited with {done.returncode}: {said}")
        try:
            out = json.loads(done.stdout.strip().splitlines()[-1])
            fps = float(out["fps"])
        except (IndexError, ValueError, KeyError, TypeError):
            raise ValueError(f"--baseline-cmd: expected a JSON line with 'fps' from {self.argv[0]}, got "
                             f"{done.stdout.strip()[-200:]!r}") from None
        cpu_s = out.get("cpu_seconds")
        return fps, (float(out.get("frames", self.frames)) / float(cpu_s) if cpu_s else fps)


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
    start, box = seq.first_box()
    stop = min(len(seq), start + args.frames)
    cache = FrameCache(seq, start=start, stop=stop, max_bytes=None)  # every frame decoded first: timing excludes decoding
    cache.load(progress=True)
    load_before = os.getloadavg()

    base: dict[str, Any] = {
        t: load_params(t, Path(params_files[t]) if t in params_files else None, presets.get(t, "default")) for t in trackers
    }
    # (tracker, setting, params): the preset rows first, then the sweeps.
    jobs: list[tuple[str, str, Any]] = [(t, "", base[t]) for t in trackers]
    if args.sweep:
        for t in (t for t in trackers if t in _SWEEP_FIELDS):
            radius_field, m_field = _SWEEP_FIELDS[t]
            points = [(radius_field, r) for r in SWEEP_RADII] + [(m_field, m) for m in SWEEP_FEATURES]
            jobs += [(t, f"{f}={v:g}", replace_path(base[t], f, v)) for f, v in points]
    for t, _, p in jobs:
        _warm_up(seq, cache, t, p)
    with tempfile.TemporaryDirectory(prefix="ctrack-bench-") as tmp:
        baseline = Baseline(args.baseline_cmd, cache, box, Path(tmp)) if args.baseline_cmd else None
        excl: list[list[float]] = [[] for _ in jobs]
        cpu: list[list[float]] = [[] for _ in jobs]
        incl: list[list[float]] = [[] for _ in jobs]
        serial: list[list[float]] = [[] for _ in jobs]
        one: list[list[float]] = [[] for _ in jobs]
        no_cache: list[list[float]] = [[] for _ in jobs]
        workers = decode_workers(seq)
        base_fps: list[float] = []
        base_cpu: list[float] = []
        # Rounds outermost: every measurement once per round, so the machine's load drifts over all alike.
        # Progress advances between measurements only, so it never runs inside a timed loop.
        for _ in _progress(range(args.runs), desc="bench rounds"):
            if baseline is not None:
                f, c = baseline.run()
                base_fps.append(f)
                base_cpu.append(c)
            for j, (t, setting, p) in enumerate(jobs):
                f, c = _time_excl(seq, cache, t, p)
                excl[j].append(f)
                cpu[j].append(c)
                if not setting:
                    incl[j].append(_time_incl(seq, start, stop, t, p, threaded=True))
                    serial[j].append(_time_incl(seq, start, stop, t, p, threaded=False))
                    if workers > 1:
                        one[j].append(_time_incl(seq, start, stop, t, p, threaded=True, workers=1))
                    if seq.parallel_loads:  # a reader's files (a rendered scene has no decoding to cache)
                        no_cache[j].append(_time_incl(seq, start, stop, t, p, threaded=True, disk_cache=False))
    med = statistics.median
    rows: list[SpeedRow] = []
    if baseline is not None:
        rows.append(SpeedRow(args.baseline_name, "--baseline-cmd", med(base_fps), None, med(base_cpu), tuple(base_fps),
                             None))
    for j, (t, setting, _) in enumerate(jobs):
        rows.append(SpeedRow(t, setting, med(excl[j]), med(incl[j]) if incl[j] else None, med(cpu[j]), tuple(excl[j]),
                             None, med(serial[j]) if serial[j] else None,
                             fps_incl_one_decoder=med(one[j]) if one[j] else None,
                             fps_incl_no_cache=med(no_cache[j]) if no_cache[j] else None))
    mil = next((r.fps_excl for r in rows if r.tracker == "mil" and r.setting == ""), None)
    ref = rows[0].fps_excl if baseline is not None else None
    rows = [SpeedRow(**{**asdict(r), "ratio_to_mil": r.fps_excl / mil if mil else None,
                        "ratio_to_baseline": r.fps_excl / ref if ref else None}) for r in rows]
    w, h = seq.image_size
    return {
        "sequence": seq.name,
        "image_wh": [w, h],
        "frames": stop - start,
        "runs": args.runs,
        "cv2_threads": args.threads,
        "cpus": sorted(os.sched_getaffinity(0)),
        "load_avg_before": list(load_before),
        "load_avg_after": list(os.getloadavg()),
        "baseline_cmd": args.baseline_cmd,
        "decode_workers": workers,  # Prefetch threads behind fps_incl
        "decode_cache": str(decoded_images.folder()) if decoded_images.budget_bytes() else None,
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
        f"cv2 threads {result['cv2_threads']}, cpus {result['cpus']}{_load_said(result)})",
        f"{'tracker':<10} {'setting':<28} {'fps (no decode)':>16} {'fps (decode)':>13} {'1 dec.':>7} {'serial':>7} "
        f"{'no cache':>8} {'dec/no':>7} {'× mil':>7} "
        f"{'× base':>7} {'CPU-time fps':>13} {'× mil':>7} {'× base':>7}",
    ]
    rows = result["rows"]
    mil_cpu = next((r["cpu_fps_excl"] for r in rows if r["tracker"] == "mil" and not r["setting"]), None)
    base_cpu = rows[0]["cpu_fps_excl"] if result.get("baseline_cmd") else None

    def num(v: float | None, fmt: str = ".1f") -> str:
        return "" if v is None else format(v, fmt)

    for r in rows:
        t = r["tracker"]
        if r["setting"] == "--baseline-cmd":
            base = "(--baseline-cmd)"
        else:
            base = f"({result['presets'][t]}" + (f" + {Path(result['params_files'][t]).name})"
                                                   if t in result["params_files"] else ")")
        lines.append(f"{t:<10} {r['setting'] if r['setting'] and r['setting'] != '--baseline-cmd' else base:<28} "
                     f"{r['fps_excl']:>16.1f} {num(r['fps_incl']):>13} {num(r.get('fps_incl_one_decoder')):>7} "
                     f"{num(r.get('fps_incl_serial')):>7} {num(r.get('fps_incl_no_cache')):>8} "
                     f"{num(_incl_ratio(r), '.2f'):>7} "
                     f"{num(r['ratio_to_mil']):>7} {num(r.get('ratio_to_baseline'), '.2f'):>7} "
                     f"{r['cpu_fps_excl']:>13.1f} {num(r['cpu_fps_excl'] / mil_cpu if mil_cpu else None):>7} "
                     f"{num(r['cpu_fps_excl'] / base_cpu if base_cpu else None, '.2f'):>7}")
    if not any(r["tracker"] == "mil" for r in rows):
        lines.append("(no mil in --trackers: no ratios to mil)")
    return "\n".join(lines)


def _incl_ratio(row: dict[str, Any]) -> float | None:
    """Decoding-included over decoding-excluded fps (issue 21 asks ≥ 0.7 for rgbd on two cores)."""
    return row["fps_incl"] / row["fps_excl"] if row.get("fps_incl") and row["fps_excl"] else None


def _load_said(result: dict[str, Any]) -> str:
    before, after = result.get("load_avg_before"), result.get("load_avg_after")
    return f", load {before[0]:.1f} → {after[0]:.1f}" if before and after else ""


def _runs_said(runs: int) -> str:
    return "one run (no median)" if runs == 1 else f"median of {runs} runs"


def run(args: argparse.Namespace) -> int:
    result = measure(args)
    print(json.dumps(result) if args.json else render(result))
    return 0
