"""Write every tracker's results and per-frame trace (timing left out) on scenes on disk, for a before/after cmp.

    python scripts/regress_runs.py SCENES_DIR OUT_DIR [--trackers rgbd,ct,ct-kalman,vrv] [--seeds 0,1,2]

SCENES_DIR holds sequences written by ``ctrack synth NAME --out SCENES_DIR/NAME-S --seed S`` (or any dataset
folders). For each (scene, tracker, seed) it writes OUT_DIR/SCENE/TRACKER-sSEED.txt (the boxes, as ``ctrack
track`` writes them) and .jsonl (``ctrack track --trace`` without ``time_ms``). Run it once on the old code
and once on the new one, then ``diff -r OLD NEW`` (or cmp file by file): a speed change that keeps results
leaves no difference. The code run is this script's own checkout, whichever venv runs it (so one venv can
run an old checkout's copy of the script against the new one's); the first line printed names it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

CHECKOUT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(CHECKOUT))  # not the venv's editable install, which may be another checkout

from app.running import FrameCache, iter_records_json, load_params, open_sequence_arg, track  # noqa: E402
from sessions.results import write_results  # noqa: E402
from tracker import registry  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--trackers", default="rgbd,ct,ct-kalman,vrv")
    ap.add_argument("--seeds", default="0,1,2")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    import app

    print(f"regress_runs: code from {Path(app.__file__).resolve().parents[1]}", flush=True)
    for scene in sorted(p for p in args.scenes.iterdir() if p.is_dir()):
        seq = open_sequence_arg(str(scene))
        start, _ = seq.first_box()
        cache = FrameCache(seq, start=start, max_bytes=None)  # decoded once for all its runs
        for name in args.trackers.split(","):
            params = load_params(name)
            for seed in seeds if registry.get(name).randomised else seeds[:1]:
                outcome = track(seq, name, params, seed=seed, frames=cache, start=start)
                out = args.out / scene.name
                out.mkdir(parents=True, exist_ok=True)
                write_results(out / f"{name}-s{seed}.txt", outcome.boxes, seq.gt_origin)
                with open(out / f"{name}-s{seed}.jsonl", "w") as f:
                    for rec in iter_records_json(outcome):
                        rec.pop("time_ms")
                        f.write(json.dumps(rec) + "\n")
                print(f"{scene.name} {name} s{seed}: {outcome.stats.fps:.0f} fps", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
