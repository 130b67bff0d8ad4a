"""Result files: one ``x,y,w,h`` line per frame in the dataset's own GT convention, ``nan,nan,nan,nan`` = absent.

OTB results are 1-based like OTB's GT (so the OTB toolkit scores them as they are); every other
format ctrack reads is 0-based. ``origin`` is the dataset's ``Sequence.gt_origin``.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Iterable
from pathlib import Path

from sessions.errors import DatasetError
from sessions.readers._common import read_text_lines
from tracker.types import BoxXYWH

_SPLIT = re.compile(r"[,\t ]+")


def format_line(box: BoxXYWH | None, origin: int) -> str:
    if box is None:
        return "nan,nan,nan,nan"
    x, y, w, h = box
    return ",".join(_fmt(v) for v in (x + origin, y + origin, w, h))


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.3f}".rstrip("0").rstrip(".")


def write_results(path: Path, boxes: Iterable[BoxXYWH | None], origin: int) -> None:
    """Write atomically (temp file + rename) so a crashed run never leaves a half file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            for box in boxes:
                f.write(format_line(box, origin) + "\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_results(path: Path, origin: int, n_frames: int | None = None) -> list[BoxXYWH | None]:
    """Parse a result file; errors name the file and line. Fewer lines than frames is an error when
    ``n_frames`` is given (a results file must cover the whole sequence)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "results file not found")
    boxes: list[BoxXYWH | None] = []
    for lineno, raw in enumerate(read_text_lines(path), start=1):
        line = raw.strip()
        if not line:
            continue
        parts = _SPLIT.split(line)
        if len(parts) < 4:
            raise DatasetError(path, f"expected 4 values x,y,w,h, got {len(parts)}: {line!r}", line=lineno)
        try:
            x, y, w, h = (float(p) for p in parts[:4])
        except ValueError:
            raise DatasetError(path, f"expected numbers x,y,w,h, got {line!r}", line=lineno) from None
        if any(math.isnan(v) for v in (x, y, w, h)):
            boxes.append(None)
            continue
        if w <= 0 or h <= 0:
            raise DatasetError(path, f"expected positive width and height, got w={w}, h={h}", line=lineno)
        boxes.append(BoxXYWH(x - origin, y - origin, w, h))
    if n_frames is not None and len(boxes) != n_frames:
        raise DatasetError(path, f"expected {n_frames} result lines (one per frame), got {len(boxes)}")
    return boxes
