"""``ctrack report RESULTS_OR_STUDY... --out report.html``: success/precision plots, the per-sequence
table, rgbd's feedback strips and how the results were made, in one self-contained HTML file.

An input is a stored run of the session store, ``run:ID`` (``ctrack session runs NAME`` lists the
ids); runs of one session with the same tracker and parameters are that tracker's seeds.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from app.report.records import ResultsRecord, records_from_runs
from sessions.evaluate import PROTOCOLS

RUN_PREFIX = "run:"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="an HTML report (success/precision plots, table, provenance) of results")
    p.add_argument("inputs", nargs="+", metavar="RESULTS_OR_STUDY",
                   help="run:ID, a finished run of the session store (several runs of one tracker: its seeds)")
    p.add_argument("--out", required=True, type=Path, metavar="report.html")
    p.add_argument("--pdf", type=Path, default=None, metavar="report.pdf", help="also write the table and plots as a PDF")
    p.add_argument("--protocol", choices=PROTOCOLS, default="princeton",
                   help="which frames count (default princeton; vot-lt adds tracking precision/recall)")
    p.add_argument("--title", default="ctrack report")
    p.add_argument("--home", type=Path, default=None, help="session store for run:ID (default: $CTRACK_HOME, else ./ctrack-data)")
    p.set_defaults(run=run)


def load_inputs(inputs: list[str], home: Path | None) -> list[ResultsRecord]:
    run_ids = []
    for item in inputs:
        if not item.startswith(RUN_PREFIX):
            raise ValueError(f"{item!r}: expected run:ID (a stored run; ctrack session runs NAME lists them)")
        try:
            run_ids.append(int(item[len(RUN_PREFIX):]))
        except ValueError:
            raise ValueError(f"{item!r}: expected run:ID with a numeric id") from None
    from sessions.store import Store, default_home

    with Store(home or default_home()) as store:
        return records_from_runs(store, run_ids)


def run(args: argparse.Namespace) -> int:
    from app.report.curves import evaluate_records
    from app.report.html import render_html, write_pdf  # matplotlib: only when a report is made

    t0 = time.perf_counter()
    records = load_inputs(args.inputs, args.home)
    ev = evaluate_records(records, args.protocol)
    _write_atomic(args.out, render_html(ev, args.title))
    if args.pdf is not None:
        write_pdf(ev, args.pdf, args.title)
    print(f"report: {len(ev.names)} tracker(s) × {len(ev.sequences)} sequence(s) -> {args.out}"
          + (f", {args.pdf}" if args.pdf else "") + f" ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


def _write_atomic(path: Path, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
