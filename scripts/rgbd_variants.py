"""Parameter variants of a tracker on randomised scenes, each scene rendered once for all its runs (issue 22 §3).

    python scripts/rgbd_variants.py --scenes 0,1,19 --seeds 1 VARIANTS.json OUT.jsonl [--cache DIR]
    python scripts/rgbd_variants.py --summary OUT.jsonl

VARIANTS.json maps a variant name to parameter overrides (as ``ctrack track --params``), e.g.
``{"default": {}, "-coast": {"feedback": {"coast_frames": 0}}}``; ``"_tracker"`` in a variant picks another
tracker (default rgbd). One JSON line per (scene, variant, CT seed) is appended to OUT.jsonl: SR (%, Princeton
rule, as ``ctrack table``) and the tracker's fps on CPU time (decoding and rendering excluded). Rendering a
400-frame scene costs ~10× a tracker run, so a sweep over many variants is run here rather than as one
``ctrack table`` per variant. ``--cache DIR`` keeps each rendered scene losslessly (PNG colour, zlib float32
depth; ~250 MB a scene) for the next invocation.
"""

from __future__ import annotations

import argparse
import collections
import json
import pickle
import sys
import time
import zlib
from pathlib import Path

import cv2
import numpy as np

from sessions.evaluate import evaluate
from sessions.frames import GroundTruth
from sessions.synthetic import make_scenario
from tracker import registry
from tracker.types import run_sequence

Frames = list[tuple[np.ndarray, np.ndarray | None]]


def _scene(seed: int, cache: Path | None) -> tuple[Frames, list[GroundTruth]]:
    seq = make_scenario("random", seed=seed)
    path = cache / f"random-{seed}.pkl" if cache else None
    if path is not None and path.exists():
        enc = pickle.loads(path.read_bytes())
        return [(cv2.imdecode(np.frombuffer(c, np.uint8), cv2.IMREAD_COLOR),
                 np.frombuffer(zlib.decompress(d), np.float32).reshape(shape)) for c, d, shape in enc], seq.ground_truth
    frames: Frames = [(f.colour_bgr, f.depth_m) for f in seq]
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        enc = [(cv2.imencode(".png", c)[1].tobytes(), zlib.compress(np.ascontiguousarray(d).tobytes(), 1), d.shape)
               for c, d in frames if d is not None]
        path.with_suffix(".tmp").write_bytes(pickle.dumps(enc))
        path.with_suffix(".tmp").replace(path)
    return frames, seq.ground_truth


def run(scenes: list[int], seeds: int, variants: dict[str, dict], out: Path, cache: Path | None) -> None:
    with out.open("a") as sink:
        for scene in scenes:
            frames, gt = _scene(scene, cache)
            for name, over in variants.items():
                over = dict(over)
                tracker = over.pop("_tracker", "rgbd")
                params = registry.get(tracker).params_from_dict(over or None)
                for seed in range(seeds):
                    t0 = time.process_time()
                    records = list(run_sequence(registry.create(tracker, params, seed), iter(frames), gt[0].box_xywh))
                    cpu_s = time.process_time() - t0
                    sr = evaluate(gt, [r.box_xywh for r in records]).sr
                    sink.write(json.dumps({"scene": scene, "variant": name, "seed": seed, "sr": sr,
                                           "fps": len(frames) / cpu_s if cpu_s > 0 else None}) + "\n")
                    sink.flush()


def summary(files: list[Path]) -> str:
    """Mean SR per scene and variant (over its seeds), and the mean over the scenes every variant has."""
    by: dict[str, dict[int, list[float]]] = collections.defaultdict(lambda: collections.defaultdict(list))
    for f in files:
        for line in f.read_text().splitlines():
            r = json.loads(line)
            by[r["variant"]][r["scene"]].append(r["sr"])
    names = list(by)
    scenes = sorted({s for v in by.values() for s in v})
    common = [s for s in scenes if all(by[v].get(s) for v in names)]
    lines = ["| scene | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for s in scenes:
        cells = [f"{np.mean(by[v][s]):.1f}" if by[v].get(s) else "" for v in names]
        lines.append(f"| {s} | " + " | ".join(cells) + " |")
    means = [f"**{np.mean([np.mean(by[v][s]) for s in common]):.1f}**" if common else "" for v in names]
    lines.append(f"| mean ({len(common)}) | " + " | ".join(means) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="*", type=Path)
    ap.add_argument("--scenes", default="")
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--summary", action="store_true")
    args = ap.parse_args()
    if args.summary:
        print(summary(args.files))
        return 0
    if len(args.files) != 2 or not args.scenes:
        ap.error("expected --scenes A,B,... VARIANTS.json OUT.jsonl (or --summary OUT.jsonl...)")
    variants = json.loads(args.files[0].read_text())
    run([int(s) for s in args.scenes.split(",")], args.seeds, variants, args.files[1], args.cache)
    return 0


if __name__ == "__main__":
    sys.exit(main())
