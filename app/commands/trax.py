"""``ctrack trax --tracker NAME``: any ctrack tracker as a TraX server, so the VOT toolkit can run it.

The toolkit starts this command (``trackers.ini``: ``protocol = trax``; ``--write-config DIR`` writes
the section) and talks TraX over the process's stdin/stdout: an ``initialize`` request with image
paths and the target's rectangle, then one ``frame`` request per image. Each reply is the tracker's
box with its ``confidence`` (``StepResult.score``; none on the initialisation frame).

* Images are files (``Image.PATH``): colour is decoded as ctrack's readers decode it, and for
  trackers that use depth the server asks for ``color`` and ``depth`` channels and converts the
  depth PNG (millimetres) with the VOT reader's own helper — so TraX boxes equal ``ctrack track``'s.
* A new ``initialize`` (multistart experiments re-initialise often) builds a fresh tracker with the
  same seed, as ``ctrack track`` does for one run.
* Target absent (``--absent``): ``empty`` replies an empty rectangle — right for short-term and
  multistart stacks (vot2022/rgbd), whose accuracy and EAO read an empty region as "no target";
  ``lastbox`` replies the last reported box with confidence ``ABSENT_CONFIDENCE`` — right for
  long-term stacks (vot2019–2021 rgbd), whose recall counts an empty region on an absent frame as a
  perfect overlap and can exceed 1, while a low confidence lets the Pr/Re thresholds drop the box.

The ``trax`` module is PyPI's ``vot-trax`` (``pip install 'ctrack[vot]'``), not PyPI's ``trax``.
"""

from __future__ import annotations

import argparse
import math
import re
import shlex
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.running import load_params
from sessions.errors import DatasetError
from sessions.readers._common import decode_colour
from sessions.readers.vot import read_depth_png
from tracker import registry
from tracker.types import BoxXYWH, StepResult, Tracker

ABSENT_CONFIDENCE = -1e9
"""Confidence of a last-seen box sent in place of "absent" (``--absent lastbox``): below any score a
tracker reports while it sees the target, so every Pr/Re threshold but -inf drops that box."""
ABSENT_MODES = ("empty", "lastbox")
CONFIG_FILE = "trackers.ini"
TOOLKIT_TIMEOUT_S = 300
"""What ``--write-config`` asks the toolkit to wait for a reply: numba compiles CT's kernels on a
process's first frame (cached after), which on a loaded machine exceeds the toolkit's 30 s default."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trax", help="serve a tracker over TraX for the VOT toolkit (pip install 'ctrack[vot]')")
    p.add_argument("--tracker", required=True, help="tracker name: " + ", ".join(registry.names()))
    p.add_argument("--seed", type=int, default=0, help="random seed of randomised trackers")
    p.add_argument("--params", type=Path, default=None, metavar="PARAMS.json", help="parameters overriding the preset")
    p.add_argument("--preset", default="default", help="parameter preset (default, paper, ...)")
    p.add_argument("--absent", choices=ABSENT_MODES, default="empty",
                   help="reply to 'target absent': an empty rectangle (short-term/multistart stacks, default) or "
                        "the last box with a very low confidence (long-term stacks)")
    p.add_argument("--write-config", type=Path, default=None, metavar="DIR",
                   help=f"write this command's section into DIR/{CONFIG_FILE} (a VOT workspace) and exit")
    p.add_argument("--name", default=None, help="tracker identifier in trackers.ini (default ctrack_TRACKER)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    spec = registry.get(args.tracker)
    params = load_params(args.tracker, args.params, args.preset)
    if args.write_config is not None:
        path, name = write_config(args)
        print(f"trax: wrote [{name}] to {path}", file=sys.stderr)
        return 0
    return serve(lambda: registry.create(spec.name, params, seed=args.seed), uses_depth=spec.uses_depth,
                 absent=args.absent, name=spec.name)


@dataclass
class Replier:
    """Turns a tracker's per-frame result into the TraX reply (box, confidence) under an absent mode."""

    absent: str
    last: BoxXYWH | None = None

    def reply(self, result: StepResult) -> tuple[tuple[float, float, float, float], dict[str, str]]:
        props: dict[str, str] = {}
        if result.box_xywh is not None:
            self.last = result.box_xywh
            if result.score is not None and math.isfinite(result.score):
                props["confidence"] = repr(float(result.score))
            return tuple(float(v) for v in result.box_xywh), props  # type: ignore[return-value]
        if self.absent == "lastbox" and self.last is not None:
            props["confidence"] = repr(ABSENT_CONFIDENCE)
            return tuple(float(v) for v in self.last), props  # type: ignore[return-value]
        return (0.0, 0.0, 0.0, 0.0), props


def load_request_images(images: dict[str, Any], frame: int, uses_depth: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """(colour BGR, depth metres or None) of a request's image paths, decoded as the readers do."""
    colour_path = Path(images["color"].path())
    colour = decode_colour(colour_path, frame)
    if not uses_depth:
        return colour, None
    if "depth" not in images:
        raise DatasetError(colour_path, "the TraX request has no depth image (the stack has no depth channel)",
                           frame=frame)
    h, w = colour.shape[:2]
    return colour, read_depth_png(Path(images["depth"].path()), frame, (w, h))


def serve(make_tracker: Callable[[], Tracker], *, uses_depth: bool, absent: str, name: str) -> int:
    """The TraX loop on this process's stdin/stdout until the client quits."""
    try:
        from trax import Image, Rectangle, Region, Server, TraxStatus
    except ImportError:
        raise ValueError("the TraX server needs PyPI's vot-trax: pip install 'ctrack[vot]' "
                         "(PyPI's 'trax' is an unrelated library)") from None
    channels = ["color", "depth"] if uses_depth else ["color"]
    server = Server([Region.RECTANGLE], [Image.PATH], image_channels=channels, tracker_name=f"ctrack-{name}",
                    tracker_description=f"ctrack {name} over TraX")
    tracker: Tracker | None = None
    replier = Replier(absent)
    frame = 0
    try:
        while True:
            request = server.wait()
            if request.type == TraxStatus.QUIT:
                break
            if request.type == TraxStatus.INITIALIZE:
                frame = 0
                x, y, w, h = request.objects[0][0].bounds()
                tracker, replier = make_tracker(), Replier(absent)
                colour, depth = load_request_images(request.image, frame, uses_depth)
                result = tracker.init(colour, depth, BoxXYWH(float(x), float(y), float(w), float(h)))
            else:
                if tracker is None:
                    raise ValueError("TraX: a frame request before initialize")
                frame += 1
                colour, depth = load_request_images(request.image, frame, uses_depth)
                result = tracker.step(colour, depth)
            box, props = replier.reply(result)
            server.status([(Rectangle.create(*box), props)])
    except (DatasetError, ValueError) as err:
        server.quit(reason=str(err))
        raise
    server.quit()
    return 0


# --------------------------------------------------------------------------------------------------
# trackers.ini


def tracker_command(args: argparse.Namespace) -> list[str]:
    """The command the toolkit runs: this installation's ctrack with this call's options."""
    exe = Path(sys.executable).with_name("ctrack")
    argv = [str(exe)] if exe.is_file() else [sys.executable, "-m", "app.cli"]
    argv += ["trax", "--tracker", args.tracker, "--seed", str(args.seed), "--absent", args.absent]
    if args.params is not None:
        argv += ["--params", str(Path(args.params).resolve())]
    if args.preset != "default":
        argv += ["--preset", args.preset]
    return argv


def config_section(args: argparse.Namespace, workspace: Path) -> tuple[str, str]:
    name = args.name or f"ctrack_{args.tracker}".replace("-", "_")
    if not re.fullmatch(r"[A-Za-z0-9_-]+", name):
        raise ValueError(f"--name: expected letters, digits, '_' or '-', got {name!r}")
    lines = [
        f"[{name}]",
        f"label = ctrack {args.tracker}",
        "protocol = trax",
        f"command = {shlex.join(tracker_command(args))}",
        f"timeout = {TOOLKIT_TIMEOUT_S}",
        # numba caches CT's compiled kernels here, so each tracker process the toolkit starts after
        # the first skips the compile (the installed package may not be writable).
        f"env_NUMBA_CACHE_DIR = {(workspace / '.ctrack-numba-cache').resolve()}",
    ]
    return name, "\n".join(lines) + "\n"


def write_config(args: argparse.Namespace) -> tuple[Path, str]:
    """Add or replace this tracker's section in DIR/trackers.ini, keeping every other section as it was."""
    workspace = Path(args.write_config)
    workspace.mkdir(parents=True, exist_ok=True)
    path = workspace / CONFIG_FILE
    name, section = config_section(args, workspace)
    text = path.read_text(encoding="utf-8") if path.is_file() else ""
    kept, skipping = [], False
    for line in text.splitlines(keepends=True):
        header = re.match(r"\s*\[([^\]]+)\]", line)
        if header:
            skipping = header.group(1).strip() == name
        if not skipping:
            kept.append(line)
    body = "".join(kept).rstrip("\n")
    path.write_text((body + "\n\n" if body else "") + section, encoding="utf-8")
    return path, name
