"""``ctrack export-rrd SEQ_DIR --tracker NAME --out RUN.rrd``: run a tracker and save it as a rerun recording.

The recording holds the JPEG-compressed frames, GT and tracker boxes, and for ``rgbd`` both trackers'
positions, d_CD/d_D/s_hist and the fired Table 1 row (see :mod:`app.rerun_export`). Open it with
``rerun RUN.rrd`` (or ``rerun --serve-web RUN.rrd`` for the browser viewer). The web tool's Tune tab
exports its current run the same way.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.running import load_params, open_sequence_arg, parse_box, track
from sessions.evaluate import evaluate
from tracker import registry


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-rrd", help="run a tracker and save the run as a rerun .rrd recording",
                       description="Run a tracker and save the run as a rerun recording: the frames (JPEG), GT and "
                       "tracker boxes, and for rgbd both trackers' positions, d_CD/d_D/s_hist and the Table 1 row "
                       "that fired. Open it with 'rerun RUN.rrd'.")
    p.add_argument("sequence", metavar="SEQ_DIR", help="dataset folder, or synth:NAME[:SEED]")
    p.add_argument("--tracker", default="rgbd", help="tracker name: " + ", ".join(registry.names()))
    p.add_argument("--out", required=True, type=Path, metavar="RUN.rrd", help="recording to write (a .rrd file)")
    p.add_argument("--params", type=Path, metavar="PARAMS.json", help="parameters overriding the preset")
    p.add_argument("--preset", default="default", help="parameter preset (default, paper, ...)")
    p.add_argument("--init", metavar="x,y,w,h", help="initial box (0-based px) instead of the first GT box")
    p.add_argument("--start", type=int, default=None, help="frame to initialise on (default: first GT box)")
    p.add_argument("--seed", type=int, default=0, help="random seed of randomised trackers")
    p.add_argument("--format", default=None, help="dataset format (default: detected)")
    p.add_argument("--frames", type=int, default=None, help="frame count for synth: scenarios")
    p.add_argument("--jpeg-quality", type=int, default=80, help="JPEG quality of the logged frames (1-100)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from app.rerun_export import export_run

    if args.out.suffix != ".rrd":
        raise ValueError(f"--out {args.out}: expected a .rrd file name")
    seq = open_sequence_arg(args.sequence, format=args.format, frames=args.frames)
    params = load_params(args.tracker, args.params, args.preset)
    init_box = parse_box(args.init) if args.init else None
    outcome = track(seq, args.tracker, params, seed=args.seed, init_box=init_box, start=args.start, progress=True)
    span = range(outcome.start, len(seq))
    score = evaluate([seq.ground_truth[i] for i in span], [outcome.boxes[i] for i in span])
    iou = [float("nan")] * outcome.start + list(score.frames.iou)
    summary = export_run(args.out, seq, outcome.records, tracker=args.tracker, params=params,
                         metrics=score.summary(), iou=iou, jpeg_quality=args.jpeg_quality)
    print(f"{args.tracker} on {seq.name}: {summary.frames} frames ({summary.feedback_frames} with feedback), "
          f"SR {score.sr:.1f} % -> {args.out} ({summary.bytes / 1e6:.1f} MB)", file=sys.stderr)
    return 0
