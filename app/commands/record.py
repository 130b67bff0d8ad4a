"""``ctrack record SOURCE --out DIR [--frames N | --seconds S]``: record a camera (or a replay) in PTB layout."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sessions.sources import CaptureStats, Source, SourceError, open_source

SOURCE_HELP = ("openni:[URI], realsense:[SERIAL], freenect:[INDEX], or replay:DIR[@FPS] "
               "(DIR: any sequence folder or synth:NAME[:SEED])")


def open_source_arg(uri: str) -> Source:
    """The source a CLI argument names; ``replay:`` reads folders and ``synth:`` scenarios as ``ctrack track`` does."""
    from app.running import open_sequence_arg

    return open_source(uri, open_sequence=open_sequence_arg)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "record",
        help="record an RGB-D camera (or a replay) to a PTB-layout folder",
        description="Capture colour and registered depth into DIR (frames.json with timestamps and intrinsics, "
        "rgb/, depth/), readable by every ctrack command (ctrack session new NAME --sequence DIR). Capture runs on "
        "its own thread; frames the disk cannot keep up with are dropped and counted.",
    )
    p.add_argument("source", metavar="SOURCE", help=SOURCE_HELP)
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="folder to record into")
    limit = p.add_mutually_exclusive_group()
    limit.add_argument("--frames", type=int, metavar="N", help="stop after N frames from the source")
    limit.add_argument("--seconds", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--queue", type=int, default=90, metavar="N",
                   help="frames the disk writer may fall behind before frames are dropped (default 90)")
    p.add_argument("--overwrite", action="store_true", help="replace a recording already in DIR")
    p.set_defaults(run=run)


def _tick(stats: CaptureStats, written: int, dropped: int) -> None:
    print(f"record: {stats.frames} frames from the source ({stats.fps:.1f} fps), {written} written, "
          f"{dropped + stats.source_gaps} dropped", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from sessions.sources import record

    try:
        source = open_source_arg(args.source)
        summary = record(source, args.out, frames=args.frames, seconds=args.seconds, queue_size=args.queue,
                         overwrite=args.overwrite, on_tick=_tick)
    except SourceError as err:
        print(f"ctrack record: error: {err}", file=sys.stderr)
        return 2
    print(summary.line(), file=sys.stderr)
    if summary.error:
        print(f"ctrack record: stopped early: {summary.error} (the {summary.written} frame(s) recorded are kept)",
              file=sys.stderr)
        return 1
    return 0
