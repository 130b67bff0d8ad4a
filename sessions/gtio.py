"""Ground-truth files in and out of a session: OTB, Princeton (PTB), VOT/DepthTrack and ctrack JSON.

Conventions of each format (what a round trip keeps):

* ``otb`` — ``groundtruth_rect.txt``: ``x,y,w,h`` per line, **1-based**, separator comma/tab/space.
  Boxes only: OTB has no "absent" marker, so exporting a session with an absent or unlabelled frame
  before its last box is refused (naming the frame); flags, origin and keyframes are not kept.
* ``ptb`` — ``<name>.txt``: ``x,y,w,h,k`` per line, 0-based, ``NaN,NaN,NaN,NaN,k`` = absent. The 5th
  column is ignored on read (it is not a reliable index); on write it is the line number for a
  labelled row and, as PTB does, the last labelled line number for a NaN row. Keeps boxes and absent.
* ``vot`` — ``groundtruth.txt``: ``x,y,w,h`` (or an 8-number polygon, read as its bounding box),
  0-based, ``nan,nan,nan,nan`` = absent, plus ``*.tag`` files beside it (one 0/1 per frame):
  ``occlusion`` / ``full-occlusion`` / ``partial-occlusion`` → occluded, ``out-of-frame`` /
  ``out-of-view`` → out of view. Export writes ``occlusion.tag`` and ``out-of-frame.tag``.
* ``json`` — every field of every annotation (box, flags, origin, keyframe, author, time); lossless.

The line formats get one line per frame of the sequence: an unlabelled frame can only be written as a
NaN row (the same as absent; OTB, with no such row, refuses and counts them); the export report
counts them. Boxes are rounded to 2 decimals (``BOX_DECIMALS``) and written in their shortest form.

Import is one edit (one undo step, one transaction): a file with any bad line raises
:class:`~sessions.errors.DatasetError` naming file and line, and nothing stored changes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sessions.atomic import write_text_atomic
from sessions.errors import DatasetError, StoreError
from sessions.frames import GTState, Sequence
from sessions.readers._common import not_a_file, parse_box_lines, parse_json, read_text_lines, shown_value
from sessions.readers.vot import read_tag
from sessions.store.types import Annotation, Edit, Label, Origin
from tracker.types import BoxXYWH

if TYPE_CHECKING:  # the store imports this module (labels_from_sequence)
    from sessions.store import Store

FORMATS = ("otb", "ptb", "vot", "json")
JSON_FORMAT_ID = "ctrack-gt"
JSON_VERSION = 1
ORIGIN = {"otb": 1, "ptb": 0, "vot": 0}
OCCLUSION_TAGS = ("occlusion", "full-occlusion", "partial-occlusion")
OUT_OF_VIEW_TAGS = ("out-of-frame", "out-of-view")


@dataclass(frozen=True)
class ExportReport:
    """What an export wrote (``files``) and what the format could not hold (``notes``)."""

    path: Path
    format: str
    n_lines: int
    files: tuple[Path, ...]
    notes: tuple[str, ...]
    n_frames: int = 0  # frames of the sequence (a line format writes one line for each)
    unlabelled: int = 0  # of those, frames with no label (written as the format's unknown: a NaN row)

    def summary(self) -> str:
        """One line: how many frames the export covers and how many of them are unlabelled."""
        if self.format == "json":
            return f"{self.n_frames - self.unlabelled} of {self.n_frames} frames labelled"
        what = f"{self.n_lines} line(s), one per frame"
        if self.unlabelled:
            what += f"; {self.unlabelled} of {self.n_frames} frames unlabelled, written as NaN rows"
        return what


# ---- format detection -------------------------------------------------------------------------


def detect_gt_format(path: Path | str) -> str:
    """Guess a GT file's format from its name (and, for a ``.txt`` of unknown name, its first line)."""
    p = Path(path)
    name = p.name.lower()
    if name.endswith(".json"):
        return "json"
    if name.startswith("groundtruth_rect"):
        return "otb"
    if name == "groundtruth.txt":
        return "vot"
    if name.endswith(".txt"):
        lines = [ln for ln in read_text_lines(p) if ln.strip()]
        if lines and len([f for f in lines[0].replace("\t", ",").replace(" ", ",").split(",") if f]) == 5:
            return "ptb"
    raise DatasetError(p, f"cannot tell the GT format from the file name; pass --format ({'|'.join(FORMATS)})")


# ---- reading ----------------------------------------------------------------------------------


def read_gt(path: Path | str, format: str, n_frames: int) -> dict[int, Label | Annotation]:
    """Parse a GT file into per-frame labels (frames the file does not mention are left out).

    JSON entries come back as :class:`Annotation` (their author and time are kept); the line
    formats give :class:`Label` with origin ``imported``.
    """
    p = Path(path)
    if format not in FORMATS:
        raise ValueError(f"GT format {format!r}: expected one of {', '.join(FORMATS)}")
    why = not_a_file(p)
    if why is not None:
        raise DatasetError(p, f"{why} (expected a GT file)")
    try:
        if format == "json":
            return _read_json(p, n_frames)
        lines = read_text_lines(p)
    except OSError as err:
        # Permissions, I/O errors: still one line naming the file, never a traceback.
        raise DatasetError(p, f"cannot read the GT file ({err.strerror or err})") from None
    gts = parse_box_lines(
        p, lines, n_frames=n_frames, origin=ORIGIN[format],
        field_counts={"otb": (4,), "ptb": (4, 5), "vot": (4, 8)}[format], allow_nan=format != "otb",
    )
    occluded = [False] * n_frames
    out_of_view = [False] * n_frames
    if format == "vot":
        for tag in sorted(p.parent.glob("*.tag")):
            if tag.stem in OCCLUSION_TAGS or tag.stem in OUT_OF_VIEW_TAGS:
                flags = read_tag(tag, n_frames)
                target = occluded if tag.stem in OCCLUSION_TAGS else out_of_view
                for i, f in enumerate(flags):
                    target[i] = target[i] or f
    return {
        i: Label(g.box_xywh, occluded=occluded[i], out_of_view=out_of_view[i], origin=Origin.IMPORTED)
        for i, g in enumerate(gts)
        if g.state is not GTState.UNLABELLED
    }


def labels_from_sequence(seq: Sequence) -> dict[int, Label]:
    """The dataset's own GT as labels (origin ``imported``), with VOT-style tags as flags where the
    reader exposes them (``seq.tags``)."""
    tags: Mapping[str, list[bool]] = getattr(seq, "tags", {}) or {}
    n = len(seq)

    def flag(i: int, names: tuple[str, ...]) -> bool:
        return any(tags[t][i] for t in names if t in tags and i < len(tags[t]))

    return {
        i: Label(g.box_xywh, occluded=flag(i, OCCLUSION_TAGS), out_of_view=flag(i, OUT_OF_VIEW_TAGS),
                 origin=Origin.IMPORTED)
        for i, g in enumerate(seq.ground_truth[:n])
        if g.state is not GTState.UNLABELLED
    }


_JSON_KEYS = {"frame", "box", "occluded", "out_of_view", "origin", "keyframe", "author", "updated_at"}


def _read_json(p: Path, n_frames: int) -> dict[int, Label | Annotation]:
    # The readers' line reader: same missing-file/encoding errors; JSON error line numbers still hold.
    doc = parse_json(p, "\n".join(read_text_lines(p)))
    if not isinstance(doc, dict) or doc.get("format") != JSON_FORMAT_ID:
        raise DatasetError(p, f'not a ctrack GT file (expected an object with "format": "{JSON_FORMAT_ID}")')
    if doc.get("version") != JSON_VERSION:
        raise DatasetError(p, f"ctrack GT version {doc.get('version')!r} (this ctrack reads version {JSON_VERSION})")
    frames = doc.get("frames")
    if not isinstance(frames, list):
        raise DatasetError(p, '"frames" must be a list')
    out: dict[int, Label | Annotation] = {}
    for k, e in enumerate(frames):
        where = f"frames[{k}]"
        if not isinstance(e, dict):
            raise DatasetError(p, f"{where}: expected an object, got {type(e).__name__}")
        missing, unknown = sorted(_JSON_KEYS - set(e)), sorted(set(e) - _JSON_KEYS)
        if missing or unknown:
            raise DatasetError(p, f"{where}: missing keys {missing}, unknown keys {unknown}")
        f = e["frame"]
        if isinstance(f, bool) or not isinstance(f, int) or not 0 <= f < n_frames:
            raise DatasetError(p, f"{where}: frame {f!r} out of range 0..{n_frames - 1}")
        if f in out:
            raise DatasetError(p, f"{where}: frame {f} appears twice", frame=f)
        try:
            box = e["box"]
            if box is not None:
                if not isinstance(box, list) or len(box) != 4:
                    raise ValueError(f"box: expected [x, y, w, h] numbers or null, got {shown_value(box)}")
                box = BoxXYWH(*(_finite(v, "box") for v in box))
            try:
                origin = Origin(e["origin"])
            except ValueError:
                raise ValueError(f"origin: expected one of {[o.value for o in Origin]}, got {e['origin']!r}") from None
            label = Label(box, e["occluded"], e["out_of_view"], origin, e["keyframe"])
            if not isinstance(e["author"], str):
                raise ValueError(f"author: expected a string, got {e['author']!r}")
            t = _finite(e["updated_at"], "updated_at (seconds since 1970)")
        except ValueError as err:
            raise DatasetError(p, f"{where}: {err}", frame=f) from None
        out[f] = Annotation(f, label.box, label.occluded, label.out_of_view, label.origin, label.keyframe,
                            e["author"], float(t))
    return out


def _finite(v: Any, what: str) -> float:
    """A JSON number as a finite float; anything else (a bool, a string, an integer too big for a
    float, which ``float()`` refuses with OverflowError) is a ValueError naming ``what``."""
    try:
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(f := float(v)):
            return f
    except OverflowError:
        pass
    raise ValueError(f"{what}: expected a finite number, got {shown_value(v)}")



# ---- writing ----------------------------------------------------------------------------------


BOX_DECIMALS = 2  # text formats: boxes rounded to 1/100 px (annotation is not more precise than that)


def _num(v: float) -> str:
    """``v`` rounded to :data:`BOX_DECIMALS` decimals, in its shortest text (integers without a decimal point)."""
    v = round(float(v), BOX_DECIMALS) + 0.0  # + 0.0: no "-0"
    return str(int(v)) if v.is_integer() and abs(v) < 2**53 else repr(v)


def _box_text(box: BoxXYWH | None, origin: int, nan: str) -> str:
    if box is None:
        return ",".join([nan] * 4)
    return ",".join(_num(v) for v in (box.x + origin, box.y + origin, box.w, box.h))


def _atomic_write(path: Path, text: str) -> None:
    """Temp file + fsync + rename: a crash never leaves a half-written GT file.

    Failures (the target is a folder, a parent is a file, no permission, disk full) are a
    StoreError naming the file, so neither the CLI nor the web tool shows a traceback.
    """
    if path.is_dir():
        raise StoreError(f"{path}: is a folder; give the GT file's name (e.g. {path / 'groundtruth.txt'})")
    try:
        write_text_atomic(path, text, newline="\n")
    except OSError as err:
        raise StoreError(f"{path}: cannot write the GT file ({err.strerror or err})") from None


def write_gt(
    path: Path | str,
    format: str,
    annotations: list[Annotation],
    *,
    n_frames: int,
    session: str = "",
    image_size: tuple[int, int] | None = None,
) -> ExportReport:
    """Write ``annotations`` (any order; one per frame at most) in ``format`` to ``path``."""
    p = Path(path)
    if format not in FORMATS:
        raise ValueError(f"GT format {format!r}: expected one of {', '.join(FORMATS)}")
    by_frame = {a.frame: a for a in annotations}
    if format == "json":
        doc: dict[str, Any] = {
            "format": JSON_FORMAT_ID,
            "version": JSON_VERSION,
            "session": session,
            "frame_count": n_frames,
            "image_size": list(image_size) if image_size else None,
            "frames": [
                {"frame": a.frame, "box": None if a.box is None else list(a.box), "occluded": a.occluded,
                 "out_of_view": a.out_of_view, "origin": a.origin.value, "keyframe": a.keyframe,
                 "author": a.author, "updated_at": a.updated_at}
                for a in sorted(annotations, key=lambda a: a.frame)
            ],
        }
        _atomic_write(p, json.dumps(doc, indent=1) + "\n")
        labelled = len({a.frame for a in annotations if 0 <= a.frame < n_frames})
        return ExportReport(p, format, len(annotations), (p,), (), n_frames, n_frames - labelled)
    # One line per frame of the sequence, labelled or not: a file shorter than the sequence would be
    # read by every tool as a sequence that ends early.
    frames = range(n_frames)
    notes: list[str] = []
    holes = [i for i in frames if i not in by_frame]
    if format == "otb":
        bad = [i for i in frames if i not in by_frame or by_frame[i].box is None]
        if bad:
            what = "unlabelled" if bad[0] not in by_frame else "absent"
            n_holes = sum(1 for i in bad if i not in by_frame)
            raise ValueError(f"OTB cannot hold frame {bad[0]} ({what}; {len(bad)} of {n_frames} frames have no box: "
                             f"{len(bad) - n_holes} absent, {n_holes} unlabelled): OTB has no absent or unknown "
                             "marker; export as ptb, vot or json")
    if holes:
        notes.append(f"{len(holes)} of {n_frames} frames unlabelled (first: frame {holes[0]}), written as NaN rows; "
                     f"{format} cannot tell unlabelled from absent")
    flagged = [i for i in by_frame if by_frame[i].occluded or by_frame[i].out_of_view]
    if flagged and format in ("otb", "ptb"):
        notes.append(f"occluded/out-of-view flags of {len(flagged)} frame(s) not written ({format} has no flags)")
    origin = ORIGIN[format]
    nan = "NaN" if format == "ptb" else "nan"
    lines = []
    last_labelled = 0
    for i in frames:
        a = by_frame.get(i)
        box = None if a is None else a.box
        text = _box_text(box, origin, nan)
        if format == "ptb":
            if box is not None:
                last_labelled = i + 1
            text += f",{i + 1 if box is not None else last_labelled}"
        lines.append(text)
    _atomic_write(p, "".join(ln + "\n" for ln in lines))
    files = [p]
    if format == "vot":
        # Import reads every occlusion/out-of-view tag beside groundtruth.txt; one left over from the
        # dataset (full-occlusion.tag, ...) would be OR-ed into these flags on re-import. Never deleted
        # here (it is the user's file), only reported.
        ours = {"occlusion.tag", "out-of-frame.tag"}
        foreign = sorted(t.name for t in p.parent.glob("*.tag")
                         if t.name not in ours and t.stem in OCCLUSION_TAGS + OUT_OF_VIEW_TAGS)
        if foreign:
            which = "that file" if len(foreign) == 1 else "those files"
            notes.append(f"{', '.join(foreign)} already beside {p.name}: importing it back would also read "
                         f"{which}; export to an empty folder for a clean round trip")
        for tag, attr in (("occlusion", "occluded"), ("out-of-frame", "out_of_view")):
            tp = p.parent / f"{tag}.tag"
            flags = [int(bool(getattr(by_frame[i], attr))) if i in by_frame else 0 for i in frames]
            _atomic_write(tp, "".join(f"{v}\n" for v in flags))
            files.append(tp)
    return ExportReport(p, format, len(lines), tuple(files), tuple(notes), n_frames, len(holes))


# ---- store glue -------------------------------------------------------------------------------


def import_gt(
    store: Store, name: str, path: Path | str, format: str | None = None, *,
    author: str = "", replace: bool = False,
) -> Edit | None:
    """Import a GT file into session ``name`` as ONE undoable edit (None if nothing changed).

    ``replace`` also clears the frames the file does not label, so the session's GT becomes exactly
    the file's; otherwise those frames keep what they had.
    """
    p = Path(path)
    n = store.get_session(name).frame_count
    fmt = format or detect_gt_format(p)
    labels: dict[int, Label | Annotation | None] = dict(read_gt(p, fmt, n))
    return store.apply_batch(name, labels, author=author, clear_others=replace,
                             description=f"import {fmt} GT from {p.name} ({len(labels)} frames)")


def export_gt(store: Store, name: str, path: Path | str, format: str) -> ExportReport:
    """Write session ``name``'s current GT to ``path`` in ``format``."""
    info = store.get_session(name)
    return write_gt(path, format, store.annotations(name), n_frames=info.frame_count, session=name,
                    image_size=(info.fingerprint.width, info.fingerprint.height))
