"""A short VOT-layout RGB-D clip written from a synthetic Kinect scenario, for the TraX and VOT toolkit tests.

``sequence`` metadata with the colour and depth channels, ``color/%08d.png``, ``depth/%08d.png``
(16-bit millimetres), ``groundtruth.txt`` (``x,y,w,h``; ``nan,nan,nan,nan`` where the target is absent),
and an ``anchor.value`` file (1 on the first frame: where a multistart experiment starts).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sessions.synthetic import make_scenario


def write_vot_clip(folder: Path, n_frames: int = 10, scenario: str = "note", seed: int = 0) -> Path:
    seq = make_scenario(scenario, seed=seed, frames=max(n_frames, 30))
    (folder / "color").mkdir(parents=True)
    (folder / "depth").mkdir()
    gt_lines = []
    for i in range(n_frames):
        cv2.imwrite(str(folder / "color" / f"{i + 1:08d}.png"), seq.load_colour(i))
        depth_mm = np.round(seq.load_depth(i) * 1000.0).astype(np.uint16)
        cv2.imwrite(str(folder / "depth" / f"{i + 1:08d}.png"), depth_mm)
        box = seq.ground_truth[i].box_xywh
        gt_lines.append("nan,nan,nan,nan" if box is None else ",".join(f"{v:.4f}" for v in box))
    (folder / "groundtruth.txt").write_text("\n".join(gt_lines) + "\n")
    (folder / "anchor.value").write_text("\n".join(["1"] + ["0"] * (n_frames - 1)) + "\n")
    (folder / "sequence").write_text(
        f"name={folder.name}\nfps=30\nformat=default\nchannels.color=color/%08d.png\nchannels.depth=depth/%08d.png\n"
        f"channel.default=color\nlength={n_frames}\n")
    return folder
