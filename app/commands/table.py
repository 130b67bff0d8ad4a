"""``ctrack table --trackers A,B SEQ_DIR...``: the paper's Table 3/4 layout — SR and CLE per sequence and
tracker, with an fps row. Randomised trackers are reported as mean ± sd over ``--seeds K`` seeds.

The (sequence, tracker, seed) runs are Dask jobs (:mod:`app.jobs.engine`: ``--workers N`` local
processes or ``--scheduler`` a cluster). ``--json`` keeps its per-(sequence, tracker) keys and adds
each run as a record of :mod:`sessions.records` under ``"records"``.

Scenes of the randomised family (``--scenarios random:1000-1049``, ``random:test``) are also broken down by
factor (:data:`sessions.synthetic.random_scene.FACTORS`: occlusion count, exit, depth model, speed band,
distractor, size band, ...): per factor value, each tracker's SR averaged over the scenes with that value, so
a weakness shows as a row. ``--json`` adds each such cell's ``"factors"`` and a last line, the breakdown."""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path

from app.jobs import engine, inputs
from app.jobs.work import Job, SequenceRef
from app.running import load_params
from sessions.evaluate import SeedSummary
from sessions.frames import Sequence
from sessions.jsonable import to_jsonable
from sessions.records import RunRecord
from tracker import registry
from tracker.params import to_dict

# What a --json line is: one (sequence, tracker) cell, its runs as sessions.records under "records".
TABLE_FORMAT = "ctrack.table"
TABLE_VERSION = 1
# The last --json line when random scenes were run: SR per factor value and tracker.
BREAKDOWN_FORMAT = "ctrack.table.breakdown"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("table", help="run trackers over sequences and print a Table-3-style table",
                       description=__doc__.splitlines()[0] + " Each (sequence, tracker, seed) is one Dask job.")
    p.add_argument("sequences", nargs="*", metavar="SEQ_DIR",
                   help="dataset folders, synth:NAME[:SEED], and/or store sessions (session:NAME)")
    p.add_argument("--trackers", required=True, help="comma-separated tracker names")
    p.add_argument("--scenarios", default=None,
                   help="synthetic scenarios to add: comma list or 'all' (the five fixed ones); scene family seeds "
                   "as random:7, random:1000-1049 (inclusive), random:train or random:test")
    p.add_argument("--seeds", type=int, default=1, help="seeds per randomised tracker (mean ± sd)")
    p.add_argument("--seed-base", type=int, default=0, help="first seed; seeds are base..base+K-1")
    p.add_argument("--params", action="append", default=[], metavar="TRACKER=PARAMS.json",
                   help="a JSON parameter file overriding TRACKER's preset field by field (a stored run's params "
                   "file works too); repeat for several trackers")
    p.add_argument("--preset", action="append", default=[], metavar="TRACKER=PRESET",
                   help="TRACKER's parameter preset (default, paper, ..., or a set saved by `ctrack tune --save`); "
                   "repeat for several trackers")
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="deprecated: the same as --workers N")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--markdown", action="store_true", help="print a Markdown table")
    out.add_argument("--json", action="store_true",
                     help="print one JSON object per (sequence, tracker), its runs as records (sessions.records)")
    p.add_argument("--plots", type=Path, default=None, metavar="DIR",
                   help="also write the success and precision plots (overall and per sequence) as PNG and SVG "
                   "into DIR, as ctrack report draws them")
    inputs.add_arguments(p)
    engine.add_arguments(p)
    p.set_defaults(run=run)


@dataclass
class Cell:
    sequence: str
    tracker: str
    seeds: list[int] = field(default_factory=list)
    sr: list[float] = field(default_factory=list)
    cle: list[float] = field(default_factory=list)
    auc: list[float] = field(default_factory=list)
    p20: list[float] = field(default_factory=list)
    fps: list[float] = field(default_factory=list)
    frames: int = 0
    records: list[RunRecord] = field(default_factory=list)
    factors: dict[str, str] | None = None  # a random scene's factor bands

    def as_json(self) -> dict:
        def stats(values: list[float]) -> dict:
            s = SeedSummary.of(values)
            return {"mean": s.mean, "sd": s.sd, "min": s.lo, "max": s.hi, "runs": values}

        extra = {} if self.factors is None else {"factors": self.factors}
        return to_jsonable(
            {
                **extra,
                "sequence": self.sequence,
                "tracker": self.tracker,
                "seeds": self.seeds,
                "frames_scored": self.frames,
                "sr": stats(self.sr),
                "cle": stats(self.cle),
                "auc": stats(self.auc),
                "p20": stats(self.p20),
                "fps_median": statistics.median(self.fps) if self.fps else None,
                "format": TABLE_FORMAT,
                "version": TABLE_VERSION,
                "records": [r.to_json() for r in self.records],
            }
        )


def _parse_assignments(items: list[str], what: str) -> dict[str, str]:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--{what}: expected TRACKER={what.upper()}, got {item!r}")
        out[name] = value
    return out


def _sequence_specs(args: argparse.Namespace) -> list[str]:
    specs = list(args.sequences)
    if args.scenarios:
        specs += inputs.scenario_specs(args.scenarios)
    if not specs:
        raise ValueError("no sequences: give SEQ_DIR arguments and/or --scenarios")
    return specs


def table_jobs(refs: list[SequenceRef], trackers: list[str], seeds: list[int],
               params: dict[str, dict]) -> list[Job]:
    """One job per (sequence, tracker, seed); deterministic trackers run the first seed only."""
    return [Job(ref, name, params[name], seed)
            for ref in refs for name in trackers
            for seed in (seeds if registry.get(name).randomised else seeds[:1])]


def cells_of(records: list[RunRecord], refs: list[SequenceRef], trackers: list[str]) -> list[Cell]:
    """Records grouped per (sequence, tracker), in argument order, seeds ascending."""
    by_key: dict[tuple[str, str], list[RunRecord]] = {}
    for r in records:
        by_key.setdefault((r.source, r.tracker), []).append(r)
    cells = []
    for ref in refs:
        for name in trackers:
            runs = sorted(by_key.get((ref.source, name), []), key=lambda r: r.seed)
            if not runs:
                continue
            cell = Cell(ref.name, name, records=runs)
            for r in runs:
                cell.seeds.append(r.seed)
                for metric in ("sr", "cle", "auc", "p20"):
                    value = r.metrics[metric]
                    getattr(cell, metric).append(math.nan if value is None else float(value))
                cell.fps.append(r.fps)
                cell.frames = int(r.metrics["n_scored"] or 0)
            cells.append(cell)
    return cells


def run(args: argparse.Namespace) -> int:
    trackers = [t.strip() for t in args.trackers.split(",") if t.strip()]
    for t in trackers:
        registry.get(t)  # fail fast on unknown names
    if args.seeds < 1:
        raise ValueError(f"--seeds: expected >= 1, got {args.seeds}")
    if args.jobs is not None:
        print("ctrack table: --jobs is deprecated; it now means --workers (Dask worker processes)", file=sys.stderr)
        if args.workers is None and args.scheduler is None:
            args.workers = args.jobs
    seeds = list(range(args.seed_base, args.seed_base + args.seeds))
    params_files = _parse_assignments(args.params, "params")
    presets = _parse_assignments(args.preset, "preset")
    params = {name: to_dict(load_params(name, Path(params_files[name]) if name in params_files else None,
                                        presets.get(name, "default"))) for name in trackers}
    from sessions.synthetic.random_scene import RandomSequence, scene_factors

    factors: dict[str, dict[str, str]] = {}

    def keep_factors(ref: SequenceRef, seq: Sequence) -> None:
        if isinstance(seq, RandomSequence):
            factors[ref.name] = seq.factors
        elif (written := scene_factors(ref.path) if Path(ref.path).is_dir() else None) is not None:
            factors[ref.name] = written  # a random scene written by `ctrack synth random --out`

    refs = inputs.resolve(_sequence_specs(args), home=args.home, frames=args.frames, on_open=keep_factors)
    jobs = table_jobs(refs, trackers, seeds, params)
    records: list[RunRecord] = []
    failures: list[str] = []
    with engine.Engine.from_args(args, label="ctrack table") as eng:
        for done in eng.stream(jobs, desc="table"):
            if done.record is not None:
                records.append(done.record)
            else:
                failures.append(done.failure.describe())
    cells = cells_of(records, refs, trackers)
    for c in cells:
        c.factors = factors.get(c.sequence)
    rows = breakdown(cells, trackers)
    if args.json:
        for c in cells:
            print(json.dumps(c.as_json()))
        if rows:
            # "records": [] — a reader of table --json files (sessions.records.read_records) finds none here.
            print(json.dumps(to_jsonable({"format": BREAKDOWN_FORMAT, "version": TABLE_VERSION, "rows": rows,
                                          "records": []})))
    elif cells:
        print(render_table(cells, trackers, markdown=args.markdown, seeds=len(seeds)))
        if rows:
            print()
            print(render_breakdown(rows, trackers, markdown=args.markdown))
    if args.plots is not None and records:
        from app.report.plots import write_plots  # matplotlib: only when plots are asked for
        from app.report.records import records_from_run_records

        written = write_plots(records_from_run_records(records, "ctrack table"), args.plots)
        print(f"ctrack table: {len(written)} plot files in {args.plots}", file=sys.stderr)
    for line in failures:
        print(f"ctrack table: failed: {line}", file=sys.stderr)
    if failures:
        print(f"ctrack table: {len(failures)} of {len(jobs)} jobs failed; the table holds the others", file=sys.stderr)
        return 1
    return 0


def render_table(cells: list[Cell], trackers: list[str], *, markdown: bool, seeds: int) -> str:
    sequences = list(dict.fromkeys(c.sequence for c in cells))
    by_key = {(c.sequence, c.tracker): c for c in cells}
    header = ["sequence"] + [f"{t} {m}" for t in trackers for m in ("SR %", "CLE px")] + ["frames"]
    rows = []
    for s in sequences:
        row = [s]
        for t in trackers:
            c = by_key[(s, t)]
            row += [SeedSummary.of(c.sr).format(), SeedSummary.of(c.cle).format()]
        row.append(str(by_key[(s, trackers[0])].frames))
        rows.append(row)
    mean_row = ["mean"]
    for t in trackers:
        srs = [statistics.fmean(by_key[(s, t)].sr) for s in sequences]
        cles = [statistics.fmean(by_key[(s, t)].cle) for s in sequences]
        mean_row += [SeedSummary.of(srs).format().split(" ±")[0], SeedSummary.of(cles).format().split(" ±")[0]]
    mean_row.append("")
    fps_row = ["fps (median)"]
    for t in trackers:
        fps = [f for s in sequences for f in by_key[(s, t)].fps]
        median = statistics.median(fps)
        fps_row += [f"{median:.0f}" if median >= 1000 else f"{median:.1f}", ""]
    fps_row.append("")
    rows += [mean_row, fps_row]
    spread = f"mean ± sd over {seeds} seeds" if seeds > 1 else "one seed"
    note = f"SR/CLE of randomised trackers: {spread}; fps: tracker only, decoding excluded."
    return _layout(header, rows, note, markdown=markdown, left=1)


def _layout(header: list[str], rows: list[list[str]], note: str, *, markdown: bool, left: int) -> str:
    """A Markdown table, or plain columns (the first ``left`` left-aligned, the others right-aligned), then a note."""
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + f"\n\n{note}"
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    fmt = lambda r: "  ".join(v.ljust(w) if i < left else v.rjust(w) for i, (v, w) in enumerate(zip(r, widths)))  # noqa: E731
    return "\n".join([fmt(header), fmt(["-" * w for w in widths])] + [fmt(r) for r in rows] + [note])


def breakdown(cells: list[Cell], trackers: list[str]) -> list[dict]:
    """Per factor value of the random scenes among ``cells``: how many scenes have it and each tracker's SR
    (each scene's mean over seeds, then the mean over those scenes), factors and values in declared order; the
    first row is every random scene. Empty when no cell is a random scene."""
    from sessions.synthetic.random_scene import FACTORS

    scene_sr: dict[str, dict[str, float]] = {}
    scene_factors: dict[str, dict[str, str]] = {}
    for c in cells:
        if c.factors is not None:
            scene_factors[c.sequence] = c.factors
            scene_sr.setdefault(c.sequence, {})[c.tracker] = statistics.fmean(c.sr)
    if not scene_factors:
        return []

    def row(factor: str, value: str, scenes: list[str]) -> dict:
        sr = {t: statistics.fmean(scene_sr[s][t] for s in scenes) if all(t in scene_sr[s] for s in scenes) else None
              for t in trackers}
        return {"factor": factor, "value": value, "scenes": len(scenes), "sr": sr}

    rows = [row("all", "", list(scene_factors))]
    for f in FACTORS:
        for band in f.bands:
            scenes = [s for s, fac in scene_factors.items() if fac[f.name] == band]
            if scenes:
                rows.append(row(f.name, band, scenes))
    return rows


def render_breakdown(rows: list[dict], trackers: list[str], *, markdown: bool) -> str:
    header = ["factor", "value", "scenes"] + [f"{t} SR %" for t in trackers]
    body = [[r["factor"], r["value"], str(r["scenes"])]
            + ["" if r["sr"][t] is None else f"{r['sr'][t]:.1f}" for t in trackers] for r in rows]
    note = "SR per factor value: each scene's mean over seeds, averaged over the scenes with that value."
    return _layout(header, body, note, markdown=markdown, left=2)
