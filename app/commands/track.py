"""``ctrack track SEQ_DIR --tracker NAME --out RESULTS.txt``: run one tracker, write one box per frame."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tracker import registry
from app.running import iter_records_json, load_params, open_sequence_arg, parse_box, track
from sessions.results import write_results


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "track",
        help="run a tracker over a sequence and write its boxes",
        description="Run a tracker initialised from the first GT box (or --init) and write one x,y,w,h "
        "line per frame in the dataset's own GT convention (OTB: 1-based), nan,nan,nan,nan for absent.",
    )
    p.add_argument("sequence", metavar="SEQ_DIR", help="dataset folder, or synth:NAME[:SEED]")
    p.add_argument("--tracker", required=True, help="tracker name: " + ", ".join(registry.names()))
    p.add_argument("--out", required=True, type=Path, metavar="RESULTS.txt",
                   help="result file to write: one x,y,w,h line per frame, as ctrack eval reads it")
    p.add_argument("--params", type=Path, metavar="PARAMS.json", help="parameters overriding the preset")
    p.add_argument("--preset", default="default", help="parameter preset (default, paper, ...)")
    p.add_argument("--trace", type=Path, metavar="TRACE.jsonl", help="per-frame JSON records")
    p.add_argument("--init", metavar="x,y,w,h", help="initial box (0-based px) instead of the first GT box")
    p.add_argument("--start", type=int, default=None, help="frame to initialise on (default: first GT box)")
    p.add_argument("--seed", type=int, default=0, help="random seed of randomised trackers")
    p.add_argument("--format", default=None, help="dataset format (default: detected)")
    p.add_argument("--frames", type=int, default=None, help="frame count for synth: scenarios")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    seq = open_sequence_arg(args.sequence, format=args.format, frames=args.frames)
    params = load_params(args.tracker, args.params, args.preset)
    init_box = parse_box(args.init) if args.init else None
    outcome = track(
        seq, args.tracker, params, seed=args.seed, init_box=init_box, start=args.start, progress=True
    )
    write_results(args.out, outcome.boxes, seq.gt_origin)
    if args.trace:
        args.trace.parent.mkdir(parents=True, exist_ok=True)
        with open(args.trace, "w") as f:
            for rec in iter_records_json(outcome):
                f.write(json.dumps(rec) + "\n")
    print(
        f"{args.tracker} on {seq.name}: {len(outcome.records)} frames, "
        f"{outcome.stats.fps:.1f} fps (tracker only) -> {args.out}",
        file=sys.stderr,
    )
    return 0
