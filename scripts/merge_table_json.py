"""Merge ``ctrack table --json`` outputs (e.g. one per chunk of scenes) into one table and factor breakdown.

    python scripts/merge_table_json.py --trackers rgbd,ct-kalman,ct,mil --seeds 3 train-*.jsonl [--markdown]

A long run split into chunks keeps what finished; merged, the table and the breakdown are what one
``ctrack table`` over all the scenes prints (the same functions compute them).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from app.commands.table import TABLE_FORMAT, Cell, breakdown, render_breakdown, render_table
from sessions.records import RunRecord


def _runs(stats: dict) -> list[float]:
    return [math.nan if v is None else float(v) for v in stats["runs"]]  # --json writes NaN as null


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+", type=Path)
    p.add_argument("--trackers", required=True)
    p.add_argument("--seeds", type=int, required=True)
    p.add_argument("--markdown", action="store_true")
    args = p.parse_args()
    trackers = args.trackers.split(",")
    cells = []
    for path in args.files:
        for n, line in enumerate(path.read_text().splitlines(), 1):
            obj = json.loads(line)
            if obj.get("format") != TABLE_FORMAT:
                continue  # a breakdown line: recomputed over all the files below
            records = [RunRecord.from_json(r, f"{path}:{n}") for r in obj["records"]]
            cell = Cell(obj["sequence"], obj["tracker"], seeds=obj["seeds"], sr=_runs(obj["sr"]),
                        cle=_runs(obj["cle"]), auc=_runs(obj["auc"]), p20=_runs(obj["p20"]),
                        fps=[r.fps for r in records], frames=obj["frames_scored"], records=records,
                        factors=obj.get("factors"))
            cells.append(cell)
    print(render_table(cells, trackers, markdown=args.markdown, seeds=args.seeds))
    rows = breakdown(cells, trackers)
    if rows:
        print()
        print(render_breakdown(rows, trackers, markdown=args.markdown))


if __name__ == "__main__":
    main()
