"""``ctrack report RESULTS_OR_STUDY... --out report.html``: success/precision plots, the per-sequence
table, rgbd's feedback strips and how the results were made, in one self-contained HTML file.

An input is
* a results file written by ``ctrack table --json``, ``sweep --json`` or ``tune --json`` (its run
  records, :mod:`sessions.records`);
* a stored study, ``study:NAME`` (``ctrack sweep``/``tune`` print its name): its runs that kept per-frame
  data (a sweep's, a tune's ``--test`` runs);
* a stored run of the session store, ``run:ID`` (``ctrack session runs NAME`` lists the ids).
Runs on one sequence with the same tracker and parameters are that tracker's seeds; a tracker run with
several parameter sets (a sweep) gets one curve per set.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from app.report.records import ResultsRecord, records_from_run_records, records_from_runs
from sessions.atomic import write_text_atomic
from sessions.evaluate import PROTOCOLS

RUN_PREFIX = "run:"
STUDY_PREFIX = "study:"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="an HTML report (success/precision plots, table, provenance) of results")
    p.add_argument("inputs", nargs="+", metavar="RESULTS_OR_STUDY",
                   help="a table/sweep/tune --json results file, study:NAME (a stored sweep or tune), or run:ID "
                        "(a finished run of the session store); several runs of one tracker are its seeds")
    p.add_argument("--out", required=True, type=Path, metavar="report.html")
    p.add_argument("--pdf", type=Path, default=None, metavar="report.pdf", help="also write the table and plots as a PDF")
    p.add_argument("--protocol", choices=PROTOCOLS, default="princeton",
                   help="which frames count (default princeton; vot-lt adds tracking precision/recall)")
    p.add_argument("--title", default="ctrack report")
    p.add_argument("--home", type=Path, default=None,
                   help="session store for run:ID and study:NAME (default: $CTRACK_HOME, else ./ctrack-data)")
    p.set_defaults(run=run)


def load_inputs(inputs: list[str], home: Path | None) -> list[ResultsRecord]:
    """The report records of every input, in order (see the module docstring for the kinds)."""
    from sessions.records import read_records

    run_ids: list[int] = []
    studies: list[str] = []
    records: list[ResultsRecord] = []
    for item in inputs:
        if item.startswith(RUN_PREFIX):
            try:
                run_ids.append(int(item[len(RUN_PREFIX):]))
            except ValueError:
                raise ValueError(f"{item!r}: expected run:ID with a numeric id") from None
        elif item.startswith(STUDY_PREFIX) and not Path(item).exists():
            studies.append(item[len(STUDY_PREFIX):])
        else:
            path = Path(item)
            if not path.is_file():
                raise ValueError(f"{item}: no such results file (expected a table/sweep/tune --json file, "
                                 "study:NAME or run:ID)")
            records += records_from_run_records(read_records(path), where=str(path))
    if run_ids or studies:
        from sessions.store import Store, default_home

        with Store(home or default_home()) as store:
            for name in studies:
                records += records_from_run_records((r for _, r in store.studies.runs(name)),
                                                    where=f"study {name}")
            if run_ids:
                records += records_from_runs(store, run_ids)
    return records


def run(args: argparse.Namespace) -> int:
    from app.report.curves import evaluate_records
    from app.report.html import render_html, write_pdf  # matplotlib: only when a report is made

    t0 = time.perf_counter()
    records = load_inputs(args.inputs, args.home)
    ev = evaluate_records(records, args.protocol)
    write_text_atomic(args.out, render_html(ev, args.title))
    if args.pdf is not None:
        write_pdf(ev, args.pdf, args.title)
    print(f"report: {len(ev.names)} tracker(s) × {len(ev.sequences)} sequence(s) -> {args.out}"
          + (f", {args.pdf}" if args.pdf else "") + f" ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


