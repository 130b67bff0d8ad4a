"""Builders for small dataset folders in tmp_path, in each reader's layout, plus helpers to damage them.

OTB folders are generated entirely; PTB folders are built around the real annotation files (frames.json,
GT) under ../shared, so tests using :func:`make_ptb` are ``shared_data`` tests."""

from __future__ import annotations

import functools
import json
import os
import shutil
import zlib
from pathlib import Path

import cv2
import numpy as np

from tests.conftest import PTB_ANNOTATIONS

PTB_W, PTB_H = 640, 480


def png_bytes(img: np.ndarray) -> bytes:
    # Fastest zlib level: these fixtures are written on every test run.
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    assert ok
    return buf.tobytes()


def jpg_bytes(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def rotate_kinect(mm: np.ndarray) -> np.ndarray:
    """The inverse of PTB's decoding: 16-bit circular left-rotate by 3 (how the Kinect files are stored)."""
    m = mm.astype(np.uint16)
    return (m << np.uint16(3)) | (m >> np.uint16(13))


def ptb_depth_mm(frame_id: int, box: tuple[float, float, float, float] | None) -> np.ndarray:
    """Back wall 2.5 m + 10 mm per frame id, target 1.2 m inside its box, no reading in a 10 px left band."""
    mm = np.full((PTB_H, PTB_W), 2500 + 10 * frame_id, np.uint16)
    if box is not None:
        x, y, w, h = (int(v) for v in box)
        mm[max(y, 0):y + h, max(x, 0):x + w] = 1200
    mm[:, :10] = 0
    return mm


def ptb_colour(frame_id: int) -> np.ndarray:
    """Colour frame whose blue channel encodes the file's frame id (so file reuse is visible)."""
    img = np.zeros((PTB_H, PTB_W, 3), np.uint8)
    img[..., 0] = frame_id % 256
    img[..., 1] = 100
    return img


def make_ptb(tmp: Path, name: str, n_frames: int | None = None, *, rotated: bool = True,
             distinct_images: bool = True) -> Path:
    """A PTB-layout folder around the real annotation files of ``name``.

    ``n_frames`` truncates frames.json arrays and the GT file consistently. With ``distinct_images`` each
    distinct file gets its own content (frame id in the colour, GT box in the depth); without it every
    name is a hard link to one image (enough for structure tests on the long sequences).
    """
    src = PTB_ANNOTATIONS / name
    out = tmp / name
    (out / "rgb").mkdir(parents=True)
    (out / "depth").mkdir()
    meta = json.loads((src / "frames.json").read_text())
    gt_lines = (src / f"{name}.txt").read_text().splitlines()
    if n_frames is not None:
        for key in ("imageTimestamp", "imageFrameID", "depthTimestamp", "depthFrameID"):
            meta[key] = meta[key][:n_frames]
        meta["length"] = n_frames
        gt_lines = gt_lines[:n_frames]
    (out / "frames.json").write_text(json.dumps(meta))
    (out / f"{name}.txt").write_text("".join(line + "\n" for line in gt_lines))
    shutil.copyfile(src / "init.txt", out / "init.txt")
    n = meta["length"]
    if not distinct_images:
        rgb0, d0 = out / "rgb" / ".shared.png", out / "depth" / ".shared.png"
        rgb0.write_bytes(png_bytes(ptb_colour(0)))
        d0.write_bytes(png_bytes(rotate_kinect(ptb_depth_mm(0, None)) if rotated else ptb_depth_mm(0, None)))
    for i in range(n):
        rgb = out / "rgb" / f"r-{meta['imageTimestamp'][i]}-{meta['imageFrameID'][i]}.png"
        dep = out / "depth" / f"d-{meta['depthTimestamp'][i]}-{meta['depthFrameID'][i]}.png"
        if not distinct_images:
            if not rgb.exists():
                os.link(rgb0, rgb)
            if not dep.exists():
                os.link(d0, dep)
            continue
        if not rgb.exists():
            rgb.write_bytes(png_bytes(ptb_colour(meta["imageFrameID"][i])))
        if not dep.exists():
            fields = gt_lines[i].split(",") if i < len(gt_lines) else ["NaN"]
            box = None if fields[0] == "NaN" else tuple(float(v) for v in fields[:4])
            mm = ptb_depth_mm(meta["depthFrameID"][i], box)  # type: ignore[arg-type]
            dep.write_bytes(png_bytes(rotate_kinect(mm) if rotated else mm))
    return out


# Frame sizes of the shared OTB sequences the store and reader tests imitate (SOURCES.md).
OTB_SIZES = {"Couple": (320, 240), "Crossing": (360, 240), "Deer": (704, 400), "Football1": (352, 288)}


@functools.lru_cache(maxsize=None)
def _otb_scene(name: str) -> np.ndarray:
    """A generated photograph-like image a little larger than ``name``'s frames (the frames pan over it)."""
    from sessions.synthetic.procedural import dead_leaves

    w, h = OTB_SIZES[name]
    return dead_leaves(h + 40, w + 40, "mixed", np.random.default_rng(zlib.crc32(name.encode())))


def otb_copy(tmp: Path, name: str, n_images: int | None = None, gt_text: str | None = None) -> Path:
    """An OTB-layout folder ``tmp/name`` of ``n_images`` (default 10) generated JPEGs at the size of the shared
    sequence ``name`` (each frame a different view, so frames differ) and its own GT file: ``gt_text``, or
    a box drifting one pixel a frame (1-based, comma-separated). Needs no shared data."""
    n = 10 if n_images is None else n_images
    w, h = OTB_SIZES[name]
    scene = _otb_scene(name)
    out = tmp / name
    (out / "img").mkdir(parents=True)
    for i in range(n):
        dx, dy = (3 * i) % 40, (2 * i) % 40
        (out / "img" / f"{i + 1:04d}.jpg").write_bytes(jpg_bytes(scene[dy : dy + h, dx : dx + w]))
    if gt_text is None:
        sep = "\t" if name == "Couple" else ","  # as the real files (Couple's GT is TAB-separated)
        gt_text = "".join(sep.join(map(str, (w // 3 + i, h // 3 + i, w // 6, h // 4))) + "\n" for i in range(n))
    (out / "groundtruth_rect.txt").write_text(gt_text)
    return out


def replace_with_bytes(path: Path, data: bytes) -> None:
    """Replace a file (or a symlink to a shared file) by new content without touching the link target."""
    path.unlink()
    path.write_bytes(data)


def truncate_file(path: Path, keep: int) -> None:
    data = path.read_bytes()[:keep]
    replace_with_bytes(path, data)


SMALL_W, SMALL_H = 64, 48


def small_colour(i: int) -> np.ndarray:
    img = np.zeros((SMALL_H, SMALL_W, 3), np.uint8)
    img[..., 2] = 20 * i
    img[10:20, 10 + i:20 + i] = 255
    return img


def small_depth_mm(i: int) -> np.ndarray:
    mm = np.full((SMALL_H, SMALL_W), 1000 + 100 * i, np.uint16)
    mm[0, :] = 0
    return mm


def make_vot(tmp: Path, n: int = 6, gt_lines: list[str] | None = None, tags: dict[str, str] | None = None) -> Path:
    out = tmp / "vot_seq"
    (out / "color").mkdir(parents=True)
    (out / "depth").mkdir()
    for i in range(n):
        (out / "color" / f"{i + 1:08d}.jpg").write_bytes(jpg_bytes(small_colour(i)))
        (out / "depth" / f"{i + 1:08d}.png").write_bytes(png_bytes(small_depth_mm(i)))
    if gt_lines is None:
        gt_lines = ["10,10,10,10", "11.5,10,10,10", "nan,nan,nan,nan", "13,10,10.25,10"]
    (out / "groundtruth.txt").write_text("".join(line + "\n" for line in gt_lines))
    for name, text in (tags or {}).items():
        (out / f"{name}.tag").write_text(text)
    return out


# TUM fixture: colour at ~30 Hz with odd zero padding; depth offset by a few ms, one depth frame dropped.
TUM_RGB_T = ["00.0154299736023", "00.0487", "00.082", "00.1153", "00.1487", "00.182"]
TUM_DEPTH_T = ["00.0160", "00.0500", "00.0810", "00.1490", "00.1830"]  # none near 00.1153


def make_tum(tmp: Path, depth_units_per_m: float = 5000.0) -> Path:
    out = tmp / "tum_seq"
    (out / "rgb").mkdir(parents=True)
    (out / "depth").mkdir()
    rgb_lines = ["# color images", "# file: 'fixture'", "# timestamp filename"]
    for i, t in enumerate(TUM_RGB_T):
        (out / "rgb" / f"{t}.png").write_bytes(png_bytes(small_colour(i)))
        rgb_lines.append(f"{t} rgb/{t}.png")
    depth_lines = ["# depth maps", "# timestamp filename"]
    for j, t in enumerate(TUM_DEPTH_T):
        metres = small_depth_mm(j) / 1000.0
        (out / "depth" / f"{t}.png").write_bytes(png_bytes(np.rint(metres * depth_units_per_m).astype(np.uint16)))
        depth_lines.append(f"{t} depth/{t}.png")
    (out / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (out / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    return out
