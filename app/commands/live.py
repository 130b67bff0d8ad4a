"""``ctrack live SOURCE --tracker rgbd --init x,y,w,h [--record DIR] [--guide URL] [--frames N]``: track a camera live."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.commands.record import SOURCE_HELP, open_source_arg
from sessions.sources import SourceError
from tracker import registry


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "live",
        help="track a camera (or a replay) live; stream each frame's target to a robot",
        description="Track SOURCE frame by frame as it arrives, never falling behind it (after a slow step the "
        "newest frame is taken and the skip counted), printing one status line per second. Each frame's result "
        "goes out as one JSON message (schema: app/live/guide.py) to every --guide.",
    )
    p.add_argument("source", metavar="SOURCE", help=SOURCE_HELP)
    p.add_argument("--tracker", required=True, help="tracker name: " + ", ".join(registry.names()))
    p.add_argument("--init", required=True, metavar="x,y,w,h", help="the target's box in the first frame (0-based px)")
    p.add_argument("--record", type=Path, metavar="DIR", help="also record every frame to DIR (PTB layout)")
    p.add_argument("--overwrite", action="store_true", help="replace a recording already in --record DIR")
    p.add_argument("--guide", action="append", default=[], metavar="URL",
                   help="udp://HOST:PORT or ws://HOST:PORT (a WebSocket server for browsers); repeatable")
    p.add_argument("--floor", type=Path, metavar="FLOOR.json", help="floor calibration (ctrack floor) for floor_m")
    p.add_argument("--frames", type=int, metavar="N", help="stop after N frames from the source")
    p.add_argument("--out", type=Path, metavar="RESULTS.txt",
                   help="one x,y,w,h line per source frame from the first (nan where absent or never tracked)")
    p.add_argument("--trace", type=Path, metavar="TRACE.jsonl", help="every guide message, one per line")
    p.add_argument("--params", type=Path, metavar="PARAMS.json", help="parameters overriding the preset")
    p.add_argument("--preset", default="default", help="parameter preset (default, paper, ...)")
    p.add_argument("--seed", type=int, default=0, help="random seed of randomised trackers")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from app.live.guide import open_guide
    from app.live.run import LiveTracker
    from app.running import load_params, parse_box
    from sessions.floor import load_calibration
    from sessions.results import write_results

    params = load_params(args.tracker, args.params, args.preset)
    init_box = parse_box(args.init)
    floor = load_calibration(args.floor) if args.floor else None
    guides = [open_guide(url) for url in args.guide]
    try:
        for g in guides:
            print(f"live: guide stream on {g.url}", file=sys.stderr)
        try:
            live = LiveTracker(open_source_arg(args.source), args.tracker, params, init_box, seed=args.seed,
                               frames=args.frames, guides=guides, floor=floor, record_dir=args.record,
                               record_overwrite=args.overwrite, on_status=lambda st: print(st.line(), file=sys.stderr))
            summary = live.run()
        except SourceError as err:
            print(f"ctrack live: error: {err}", file=sys.stderr)
            return 2
    finally:
        for g in guides:
            g.close()
    if args.out is not None and summary.records:
        first = summary.records[0].index
        boxes = [None] * (summary.records[-1].index - first + 1)
        for r in summary.records:
            boxes[r.index - first] = r.box_xywh
        write_results(args.out, boxes, 0)
    if args.trace is not None:
        args.trace.parent.mkdir(parents=True, exist_ok=True)
        args.trace.write_text("".join(json.dumps(m.to_dict()) + "\n" for m in summary.messages))
    print(summary.line(), file=sys.stderr)
    if summary.recording is not None:
        print(summary.recording.line(), file=sys.stderr)
    if summary.error:
        print(f"ctrack live: stopped early: {summary.error}", file=sys.stderr)
        return 1
    return 0
