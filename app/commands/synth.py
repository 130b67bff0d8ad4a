"""``ctrack synth NAME --out DIR``: write a synthetic Kinect scenario in ctrack's own layout."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="write a synthetic RGB-D scenario (note, book, glove1, glove2, approach)")
    p.add_argument("name", metavar="NAME", help="scenario name, or 'list'")
    p.add_argument("--out", type=Path, help="output folder (required unless NAME is 'list')")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=None, help="frame count (default: the scenario's own)")
    p.add_argument("--overwrite", action="store_true", help="replace a sequence already in --out")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from app.running import _progress
    from sessions.synthetic import SCENARIOS, write_scenario

    if args.name == "list":
        for name, spec in SCENARIOS.items():
            print(f"{name:10s} {spec.description}")
        return 0
    if args.name not in SCENARIOS:
        raise ValueError(f"unknown scenario {args.name!r}; known: {', '.join(SCENARIOS)}")
    if args.out is None:
        raise ValueError("--out DIR is required")
    try:
        # A full scenario renders for tens of seconds: a bar on a terminal, the plain stream otherwise.
        path = write_scenario(args.name, args.out, seed=args.seed, frames=args.frames, overwrite=args.overwrite,
                              progress=lambda frames, total: _progress(frames, total=total, desc=f"synth {args.name}"))
    except FileExistsError:
        # The CLI's one-line error (main() reports ValueError), with the flag instead of the API's keyword.
        raise ValueError(f"{args.out}: a sequence already exists here (use --overwrite to replace it)") from None
    print(f"wrote {args.name} (seed {args.seed}) to {path}", file=sys.stderr)
    return 0
