"""``ctrack robot-demo [--seed N] [--json] [--out DIR]``: the paper's robotic test (Figure 11), end to end."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "robot-demo",
        help="the paper's robotic test: overhead RGB-D scene, rgbd, floor mapping, UDP, simulated robot",
        description="Render the overhead scene of the paper's Figure 11 (an orange hemisphere guided over a 0.8 m x "
        "0.6 m black box, hidden by a book at (0.6, 0.4) m), track it with rgbd, map it to the floor, stream it "
        "over UDP to a simulated robot, and print the figures against the targets (see app/robot/demo.py).",
    )
    p.add_argument("--seed", type=int, default=0, help="scene seed (path corners, speed, hold time, textures, noise)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object on stdout")
    p.add_argument("--out", type=Path, metavar="DIR", help="write figure11c.png, figures.json, guide.jsonl, robot.csv")
    p.add_argument("--floor", default="plane", choices=("plane", "homography"),
                   help="floor mapping: the depth-fitted plane anchored by the clicks (default) or the clicks' "
                        "homography")
    p.add_argument("--preset", default="default", help="rgbd parameter preset (default, paper)")
    p.add_argument("--realtime", action="store_true",
                   help="replay at 30 fps through the capture thread (frames skipped when the tracker is late) "
                        "instead of tracking every frame")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from app.robot.demo import run_demo
    from app.running import load_params

    result = run_demo(args.seed, floor_method=args.floor, realtime=args.realtime, out_dir=args.out,
                      params=load_params("rgbd", None, args.preset))
    s = result.summary
    print(f"robot-demo: seed {args.seed}, {len(result.scene)} frames; {s.line()}; {result.received} guide messages "
          f"received by the robot", file=sys.stderr)
    print("\n".join(result.target_lines()), file=sys.stderr)
    if result.files:
        print(f"robot-demo: wrote {', '.join(str(p) for p in result.files.values())}", file=sys.stderr)
    if args.json:
        print(json.dumps(result.figures))
    return 0
