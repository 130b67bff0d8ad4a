"""``ctrack floor --sequence DIR --points "u,v=x,y;..." (--out FILE | --session NAME)``: calibrate the floor."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "floor",
        help="floor calibration for robot guidance: clicked points → homography, or the depth-fitted floor plane",
        description="Map image points to floor coordinates (metres) for ctrack live --floor. With four or more "
        "points: the image-to-floor homography. With --plane: the floor plane fitted to frame N's depth (needs the "
        "sequence's intrinsics), its floor axes fixed by two or more of the points.",
    )
    p.add_argument("--sequence", required=True, metavar="DIR", help="a recording (or any sequence, synth:NAME[:SEED])")
    p.add_argument("--points", required=True, metavar="u,v=x,y;...",
                   help="image points (continuous px, as boxes) and their floor coordinates in metres")
    p.add_argument("--plane", action="store_true", help="fit the floor plane to the depth instead of a homography")
    p.add_argument("--frame", type=int, default=0, help="frame whose depth the plane is fitted to (default 0)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, metavar="FLOOR.json", help="write the calibration here")
    where.add_argument("--session", metavar="NAME",
                       help="keep it as this session's calibration (<home>/floor/NAME.json)")
    p.add_argument("--home", type=Path, default=None,
                   help="data directory for --session (default: $CTRACK_HOME, else ./ctrack-data)")
    p.set_defaults(run=run)


def parse_points(text: str) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    image, floor = [], []
    for k, item in enumerate(p for p in text.split(";") if p.strip()):
        try:
            left, right = item.split("=")
            u, v = (float(a) for a in left.split(","))
            x, y = (float(a) for a in right.split(","))
        except ValueError:
            raise ValueError(f"--points: item {k + 1} {item.strip()!r} is not u,v=x,y") from None
        image.append((u, v))
        floor.append((x, y))
    return image, floor


def run(args: argparse.Namespace) -> int:
    from app.running import open_sequence_arg
    from sessions.floor import FloorHomography, FloorPlane, save_calibration, session_calibration_path
    from sessions.sources.replay import sequence_intrinsics
    from sessions.store import default_home, validate_name

    image, floor = parse_points(args.points)
    if args.plane:
        seq = open_sequence_arg(args.sequence)
        k = sequence_intrinsics(seq)
        depth = seq.load_depth(args.frame)
        if k is None or depth is None:
            raise ValueError(f"{args.sequence}: --plane needs depth and intrinsics (frames.json K); this sequence has "
                             f"{'no intrinsics' if k is None else 'no depth'}")
        calib = FloorPlane.fit(depth, k).anchored(image, floor, k)
        detail = f"plane fitted to frame {args.frame} (inlier rms {1000 * calib.inlier_rms_m:.1f} mm)"
    else:
        calib = FloorHomography.from_points(image, floor)
        detail = f"homography through {len(image)} points (rms {100 * calib.rms_error_m():.2f} cm)"
    path = args.out if args.out is not None else session_calibration_path(args.home or default_home(),
                                                                          validate_name(args.session))
    save_calibration(calib, path)
    print(f"floor: {detail} -> {path}", file=sys.stderr)
    return 0
