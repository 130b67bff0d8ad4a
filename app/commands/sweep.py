"""``ctrack sweep SESSIONS|SEQS... --tracker rgbd --grid 'feedback.lambda1_px=15,20,30' --seeds 3``: every
grid point over every sequence and seed, as Dask jobs; a table of SR/AUC/fps per grid point, per sequence
and mean (``--json``: the same with every run's record).

The sweep is a study in the session store: each run is stored as it finishes, so rerunning the same
command after a kill or a failure runs only what is missing. ``--grid`` takes a parameter path of the
tracker's params (``feedback.lambda1_px``, ``ct_kalman.ct.search_radius_px``, or a unique suffix such as
``lambda1_px``) and values inside its declared range; several ``--grid`` options make a product.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from app.jobs import engine, inputs, space, study
from sessions.records import RunRecord
from sessions.store import Store, default_home
from sessions.store.studies import StudyKind, TrialState

FORMAT = "ctrack.sweep"
VERSION = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="a parameter grid over sequences and seeds, on Dask; stored as a study",
                       description=__doc__.split("\n\n")[0])
    study.add_arguments(p, default_seeds=3)
    p.add_argument("--grid", action="append", default=[], metavar="PATH=V1,V2,...",
                   help="a parameter and its values (repeat for a product grid)")
    p.add_argument("--markdown", action="store_true", help="print the table as Markdown")
    inputs.add_arguments(p)
    engine.add_arguments(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if not args.sequences:
        raise ValueError("give the sessions or sequences to sweep over")
    axes = space.parse_grid(args.tracker, args.grid)
    if not axes:
        raise ValueError("--grid: give at least one PATH=V1,V2,...")
    seeds = study.seed_list(args)
    base = study.base_params(args)
    points = space.grid_points(axes)
    params = [space.apply_point(args.tracker, base, p) for p in points]  # refuses a bad point before any job
    with Store(args.home if args.home is not None else default_home(), check=False) as store:
        refs = inputs.resolve(args.sequences, home=args.home, frames=args.frames, store=store)
        definition = {"tracker": args.tracker, "base": base, "grid": [[p, v] for p, v in axes],
                      "sequences": study.sequences_definition(refs), "seeds": study.seeds_for(args.tracker, seeds)}
        name = args.study or study.default_name("sweep", definition)
        info = store.studies.open(name, StudyKind.SWEEP, definition)
        stored = {r.key: (t, r) for t, r in store.studies.runs(name)}
        jobs = []
        for number, (point, full) in enumerate(zip(points, params)):
            store.studies.start_trial(name, number, point)
            jobs += [(number, j) for j in study.point_jobs(refs, args.tracker, full, point, seeds, keep_frames=True)
                     if j.key not in stored]
        per_point = len(refs) * len(study.seeds_for(args.tracker, seeds))
        total = per_point * len(points)
        print(f"ctrack sweep: study {info.name}: {len(points)} points × {len(refs)} sequences, {total} runs"
              + (f" ({total - len(jobs)} already stored)" if len(jobs) < total else ""), file=sys.stderr)
        failures = []
        if jobs:
            with engine.Engine.from_args(args, label="ctrack sweep") as eng:
                for number, job in jobs:
                    eng.submit(job, number)
                for done in eng.stream(desc="sweep"):
                    if done.record is not None:
                        store.studies.add_run(name, done.tag, done.record)
                        stored[done.record.key] = (done.tag, done.record)
                    else:
                        failures.append(done.failure.describe())
        by_trial: dict[int, list[RunRecord]] = {}
        for t, r in stored.values():
            by_trial.setdefault(t, []).append(r)
        summaries = []
        for number, point in enumerate(points):
            summary = study.PointSummary.of(by_trial.get(number, []), refs)
            complete = summary.n_runs == per_point
            store.studies.finish_trial(name, number, TrialState.COMPLETE if complete else TrialState.FAILED,
                                       _value(summary.mean("sr")), summary.as_json())
            summaries.append(summary)
    if args.json:
        print(json.dumps({
            "format": FORMAT, "version": VERSION, "study": name, "tracker": args.tracker,
            "grid": [[p, v] for p, v in axes], "seeds": study.seeds_for(args.tracker, seeds),
            "points": [{"point": p, **s.as_json()} for p, s in zip(points, summaries)],
            "records": [r.to_json() for t in sorted(by_trial) for r in sorted(by_trial[t], key=_order(refs))],
        }, allow_nan=False))
    else:
        print(render(points, summaries, refs, markdown=args.markdown))
        best = max(range(len(points)), key=lambda i: _sortable(summaries[i].mean("sr")))
        print(f"best mean SR: {space.format_point(points[best])} ({summaries[best].mean('sr'):.1f} %); "
              f"study {name} in {store.home}")
    for line in failures:
        print(f"ctrack sweep: failed: {line}", file=sys.stderr)
    if failures:
        print(f"ctrack sweep: {len(failures)} runs failed; the others are stored — rerun the same command to "
              "retry only those", file=sys.stderr)
        return 1
    return 0


def _value(v: float) -> float | None:
    return v if math.isfinite(v) else None


def _sortable(v: float) -> float:
    return v if math.isfinite(v) else -math.inf


def _order(refs: list) -> object:
    position = {r.source: i for i, r in enumerate(refs)}
    return lambda r: (position.get(r.source, len(position)), r.seed)


def render(points: list[dict], summaries: list[study.PointSummary], refs: list, *, markdown: bool) -> str:
    """One row per grid point: its values, mean SR/AUC/fps over sequences, then SR per sequence."""
    paths = list(points[0]) if points else []
    header = paths + ["SR %", "AUC", "fps"] + [f"{r.name} SR" for r in refs]
    rows = []
    for point, s in zip(points, summaries):
        per = {q.source: q for q in s.sequences}
        row = [space.format_value(point[p]) for p in paths]
        row += [f"{s.mean('sr'):.1f}", f"{s.mean('auc'):.3f}", f"{s.fps_median:.0f}"]
        row += [per[r.source].sr.format() if r.source in per else "-" for r in refs]
        rows.append(row)
    seeds = max((q.sr.n for s in summaries for q in s.sequences), default=0)
    note = (f"SR/AUC: mean over sequences of the mean over {seeds} seed{'s' if seeds != 1 else ''}; per sequence: "
            "mean ± sd over seeds; fps: median, tracker only.")
    return study.format_rows(header, rows, markdown=markdown) + "\n" + note
