"""``ctrack eval SEQ_DIR RESULTS.txt``: SR, CLE, AUC and P@20 of a result file (``--protocol`` picks
which frames count; ``vot-lt`` adds VOT long-term tracking precision, recall and F)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.running import open_sequence_arg
from sessions.errors import DatasetError
from sessions.evaluate import PROTOCOLS, Protocol, evaluate, long_term_curves
from sessions.jsonable import to_jsonable
from sessions.readers._common import read_text_lines
from sessions.results import read_results


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="score a result file against the sequence's ground truth",
                       description="Score a result file (one x,y,w,h line per frame in the dataset's own convention, "
                       "nan,nan,nan,nan = absent; as ctrack track writes it) against the sequence's ground truth: "
                       "success rate (IoU > 0.5), centre location error, AUC of the success plot and precision at "
                       "20 px (--protocol picks which frames count). The result file is read by the same rule as "
                       "the datasets' GT files.")
    p.add_argument("sequence", metavar="SEQ_DIR", help="dataset folder, or synth:NAME[:SEED]")
    p.add_argument("results", type=Path, metavar="RESULTS.txt",
                   help="one x,y,w,h line per frame (OTB: 1-based), nan,nan,nan,nan where the tracker said absent")
    p.add_argument("--json", action="store_true", help="print one JSON line instead of a table")
    p.add_argument("--format", default=None, help="dataset format (default: detected)")
    p.add_argument("--frames", type=int, default=None, help="frame count for synth: scenarios")
    p.add_argument("--protocol", choices=PROTOCOLS, default=Protocol.PRINCETON.value,
                   help="princeton (default: GT-absent frames scored), otb (only GT boxes count) or vot-lt "
                        "(adds tracking precision/recall/F over confidence thresholds)")
    p.add_argument("--confidence", type=Path, default=None, metavar="TRACE.jsonl",
                   help="per-frame confidences for vot-lt: the 'score' of ctrack track --trace "
                        "(without it every reported box counts at every threshold)")
    p.set_defaults(run=run)


def read_confidences(path: Path, n_frames: int) -> list[float | None]:
    """Per-frame ``score`` of a ``ctrack track --trace`` file (None where a frame has none)."""
    if not path.is_file():
        raise DatasetError(path, "trace file not found")
    out: list[float | None] = [None] * n_frames
    for lineno, line in enumerate(read_text_lines(path), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            frame, score = int(rec["frame"]), rec.get("score")
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise DatasetError(path, "expected a JSON object with 'frame' and 'score'", line=lineno) from None
        if not 0 <= frame < n_frames:
            raise DatasetError(path, f"frame {frame} outside the sequence's 0..{n_frames - 1}", line=lineno)
        if score is not None and not isinstance(score, (int, float)):
            raise DatasetError(path, f"score {score!r} is not a number", line=lineno)
        out[frame] = None if score is None else float(score)
    return out


def run(args: argparse.Namespace) -> int:
    seq = open_sequence_arg(args.sequence, format=args.format, frames=args.frames)
    boxes = read_results(args.results, seq.gt_origin, n_frames=len(seq))
    protocol = Protocol(args.protocol)
    score = evaluate(seq.ground_truth, boxes, protocol)
    summary = {"sequence": seq.name, "protocol": protocol.value, **to_jsonable(score.summary())}
    lt = None
    if protocol is Protocol.VOT_LT:
        conf = read_confidences(args.confidence, len(seq)) if args.confidence else None
        lt = long_term_curves([[(seq.ground_truth, boxes, conf)]])
        summary.update(precision=lt.precision_at_best, recall=lt.recall_at_best, f_score=lt.f_score,
                       f_threshold=to_jsonable(lt.thresholds[lt.best]))
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"sequence  {seq.name}" + ("" if protocol is Protocol.PRINCETON else f"  (protocol {protocol.value})"))
    print(f"frames    {score.n_scored} scored ({score.n_absent_gt} absent in GT, {score.n_lost} lost)")
    print(f"SR        {score.sr:.1f} %   (IoU > 0.5)")
    print(f"CLE       {score.cle:.1f} px")
    print(f"AUC       {score.auc:.3f}")
    print(f"P@20      {score.p20:.1f} %")
    if lt is not None:
        print(f"Pr / Re   {lt.precision_at_best:.3f} / {lt.recall_at_best:.3f}   (VOT long-term, at the best F)")
        print(f"F         {lt.f_score:.3f}   (confidence threshold {lt.thresholds[lt.best]:g})")
    return 0
