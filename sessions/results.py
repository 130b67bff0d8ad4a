"""Result files: one ``x,y,w,h`` line per frame in the dataset's own GT convention, ``nan,nan,nan,nan`` = absent.

OTB results are 1-based like OTB's GT (so the OTB toolkit scores them as they are); every other
format ctrack reads is 0-based. ``origin`` is the dataset's ``Sequence.gt_origin``.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from sessions.atomic import write_text_atomic
from sessions.errors import DatasetError
from sessions.readers._common import not_a_file, parse_box_lines, read_text_lines
from tracker.types import BoxXYWH


def format_line(box: BoxXYWH | None, origin: int) -> str:
    if box is None:
        return "nan,nan,nan,nan"
    x, y, w, h = box
    return ",".join(_fmt(v) for v in (x + origin, y + origin, w, h))


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:.3f}".rstrip("0").rstrip(".")


def write_results(path: Path, boxes: Iterable[BoxXYWH | None], origin: int) -> None:
    """Write atomically (temp file + rename) so a crashed run never leaves a half file."""
    write_text_atomic(path, "".join(format_line(box, origin) + "\n" for box in boxes))


def read_results(path: Path, origin: int, n_frames: int | None = None) -> list[BoxXYWH | None]:
    """Parse a result file by the GT readers' own rule (:func:`~sessions.readers._common.parse_box_lines`:
    four numbers a line, all-NaN = absent; a partly NaN or infinite box, a wrong field count or a blank
    line is an error naming the file and line). Fewer lines than frames is an error when ``n_frames`` is
    given (a results file must cover the whole sequence)."""
    path = Path(path)
    why = not_a_file(path)
    if why is not None:
        raise DatasetError(path, "results file not found" if why == "missing" else f"{why} (expected a results file)")
    lines = read_text_lines(path)
    boxes = parse_box_lines(path, lines, n_frames=len(lines) if n_frames is None else n_frames, origin=origin,
                            field_counts=(4,), allow_nan=True)
    if n_frames is not None and len(boxes) != n_frames:
        raise DatasetError(path, f"expected {n_frames} result lines (one per frame), got {len(boxes)}")
    return [gt.box_xywh for gt in boxes]
