"""``ctrack synth NAME --out DIR``: write a synthetic Kinect scenario in ctrack's own layout.

``ctrack synth random --seed N --out DIR`` writes scene N of the randomised family, with ``scene.json`` (what the
seed drew and on which frames what happens) beside it; ``ctrack synth random --list-factors`` prints the factors."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("synth", help="write a synthetic RGB-D scenario (note, book, glove1, glove2, approach, "
                       "or random --seed N)", description=__doc__.splitlines()[0])
    p.add_argument("name", metavar="NAME", help="scenario name, 'random' (a scene drawn by --seed), or 'list'")
    p.add_argument("--out", type=Path, help="output folder (required unless NAME is 'list' or --list-factors)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--frames", type=int, default=None, help="frame count (default: the scenario's own)")
    p.add_argument("--overwrite", action="store_true", help="replace a sequence already in --out")
    p.add_argument("--list-factors", action="store_true",
                   help="random: print the factors a seed draws, their ranges and the table's bands")
    p.add_argument("--textures", type=Path, default=None, metavar="DIR",
                   help="cut the textures from the photographs (.jpg/.png, any depth) in DIR instead of the built-in "
                   "procedural ones (default: $CTRACK_TEXTURES if set; table, bench, serve … read that variable)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from app.running import _progress
    from sessions.synthetic import FAMILIES, SCENARIOS, write_scenario
    from sessions.synthetic import random_scene

    if args.name == "list":
        for name, spec in {**SCENARIOS, **FAMILIES}.items():
            print(f"{name:10s} {spec.description}")
        return 0
    if args.name not in SCENARIOS and args.name not in FAMILIES:
        raise ValueError(f"unknown scenario {args.name!r}; known: {', '.join([*SCENARIOS, *FAMILIES])}")
    if args.list_factors:
        if args.name != random_scene.NAME:
            raise ValueError(f"--list-factors: only the '{random_scene.NAME}' family has factors, not {args.name!r}")
        print(random_scene.list_factors())
        return 0
    if args.out is None:
        raise ValueError("--out DIR is required")
    if args.seed < 0:
        raise ValueError(f"--seed: expected a non-negative integer, got {args.seed}")
    write = random_scene.write_random_scene if args.name == random_scene.NAME else (
        lambda out, **kw: write_scenario(args.name, out, **kw))
    try:
        # A full scenario renders for tens of seconds: a bar on a terminal, the plain stream otherwise.
        path = write(args.out, seed=args.seed, frames=args.frames, overwrite=args.overwrite,
                     progress=lambda frames, total: _progress(frames, total=total, desc=f"synth {args.name}"),
                     texture_dir=args.textures)
    except FileExistsError:
        # The CLI's one-line error (main() reports ValueError), with the flag instead of the API's keyword.
        raise ValueError(f"{args.out}: a sequence already exists here (use --overwrite to replace it)") from None
    print(f"wrote {args.name} (seed {args.seed}) to {path}", file=sys.stderr)
    return 0
