"""Pieces every reader shares: checked image decoding, GT-line parsing and the size bookkeeping.

Images are read with ``np.fromfile`` + ``cv2.imdecode`` rather than ``cv2.imread`` because ``imread``
returns a half-grey image (with only a warning on stderr) for a truncated JPEG; checking the end
marker ourselves turns that into a :class:`~sessions.errors.DatasetError` naming the frame. A JPEG
damaged in the middle (markers intact) decodes to garbage blocks with only libjpeg's "Corrupt JPEG
data" on stderr; the decoder's messages are listened to and it becomes a :class:`CorruptImageError`
naming the file and frame (see :func:`_imdecode_with_messages`).
"""

from __future__ import annotations

import abc
import json
import math
import os
import re
import sys
import tempfile
import threading
from collections.abc import Sequence as SeqOf
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from sessions.errors import CorruptImageError, DatasetError
from sessions.readers import _decoded
from sessions.frames import ABSENT, GroundTruth, Sequence

# JPEG ends with the EOI marker; some encoders pad a few zero bytes after it.
_JPEG_EOI = b"\xff\xd9"
# A PNG ends with the IEND chunk: zero length, type, fixed CRC.
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOI = b"\xff\xd8"


def read_image_bytes(path: Path, frame: int) -> np.ndarray:
    """Read an image file's bytes and check it is complete (JPEG EOI / PNG IEND present)."""
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except FileNotFoundError:
        raise DatasetError(path, "image file missing", frame=frame) from None
    except OSError as err:
        raise DatasetError(path, f"cannot read image file ({err.strerror})", frame=frame) from None
    raw = data.tobytes()
    if raw.startswith(_JPEG_SOI):
        if _JPEG_EOI not in raw.rstrip(b"\x00")[-4:]:
            raise DatasetError(path, "truncated JPEG (no end-of-image marker)", frame=frame)
    elif raw.startswith(_PNG_SIGNATURE):
        if not raw.endswith(_PNG_IEND):
            raise DatasetError(path, "truncated PNG (no IEND chunk)", frame=frame)
    else:
        raise DatasetError(path, f"not a JPEG or PNG file ({len(raw)} bytes)", frame=frame)
    return data


# libjpeg's warnings that mean the entropy-coded data is damaged (jerror.h JWRN_*): the image comes back
# with garbage blocks and a line on stderr that names no file.
_JPEG_DAMAGE = ("Corrupt JPEG data", "Premature end of JPEG file", "Invalid SOS parameters",
                "Inconsistent progression sequence")
# The decoders write to the process's stderr (fd 2): one decode at a time may borrow it.
_STDERR_LOCK = threading.Lock()
_capture_fd: int | None = None


def _imdecode_with_messages(data: np.ndarray, flags: int) -> tuple[np.ndarray | None, list[str]]:
    """cv2.imdecode, with what libjpeg/libpng print on stderr while decoding returned instead of printed.

    fd 2 points at a private file for the length of the call; a line another thread printed meanwhile
    (nothing the decoder says) is passed on to the real stderr afterwards.
    """
    global _capture_fd
    with _STDERR_LOCK:
        try:
            if _capture_fd is None:
                _capture_fd = os.open(tempfile.gettempdir(), os.O_RDWR | os.O_TMPFILE, 0o600)
            sys.stderr.flush()
            saved = os.dup(2)
        except OSError:  # no stderr (a daemon), no O_TMPFILE: decode without listening
            return cv2.imdecode(data, flags), []
        os.dup2(_capture_fd, 2)
        try:
            img = cv2.imdecode(data, flags)
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        size = os.fstat(_capture_fd).st_size
        if not size:
            return img, []
        text = os.pread(_capture_fd, size, 0).decode("utf-8", "replace")
        os.ftruncate(_capture_fd, 0)
        os.lseek(_capture_fd, 0, os.SEEK_SET)
    ours = [ln for ln in text.splitlines() if ln.startswith(_JPEG_DAMAGE) or ln.startswith("libpng")]
    others = [ln for ln in text.splitlines() if ln not in ours]
    if others:
        os.write(2, ("\n".join(others) + "\n").encode())
    return img, ours


def _decode(path: Path, frame: int, flags: int, what: str, listen: bool = True) -> np.ndarray:
    data = read_image_bytes(path, frame)
    # The same bytes decoded before come from the disk cache (sessions.readers._decoded); what is kept
    # there decoded cleanly, and damaged bytes are another key, so their errors are raised as below.
    if not _decoded.enabled():  # off: no hashing of every frame's bytes for a key nothing will use
        return _decode_bytes(path, frame, data, flags, what, listen)
    k = _decoded.key(data, flags)
    img = _decoded.get(k)
    if img is not None:
        return img
    img = _decode_bytes(path, frame, data, flags, what, listen)
    _decoded.put(k, img)
    return img


def _decode_bytes(path: Path, frame: int, data: np.ndarray, flags: int, what: str, listen: bool) -> np.ndarray:
    if not listen:
        img = cv2.imdecode(data, flags)
        if img is not None:
            return img
    img, messages = _imdecode_with_messages(data, flags)
    said = f" ({'; '.join(messages)})" if messages else ""
    if img is None:
        raise DatasetError(path, f"cannot decode {what}{said}", frame=frame)
    damage = [m for m in messages if m.startswith(_JPEG_DAMAGE)]
    if damage:
        raise CorruptImageError(path, f"damaged JPEG: the decoder reports {'; '.join(damage)}", frame=frame, image=img)
    return img


def decode_colour(path: Path, frame: int) -> np.ndarray:
    """H×W×3 uint8 BGR; greyscale files come back expanded to three channels (IMREAD_COLOR does it).

    Raises:
        CorruptImageError: the decoder reported damage inside the file (the decoded image is attached).
    """
    return _decode(path, frame, cv2.IMREAD_COLOR, "colour image")


def decode_grey(path: Path, frame: int) -> np.ndarray:
    """H×W uint8, for masks."""
    return _decode(path, frame, cv2.IMREAD_GRAYSCALE, "greyscale image")


def decode_depth_u16(path: Path, frame: int, size_wh: tuple[int, int]) -> np.ndarray:
    """The raw 16-bit single-channel depth map, checked against the colour size (width, height).

    Decoded without borrowing stderr (``listen=False``): libpng has no damage warning a good decode
    would need (it fails instead, and only a failed decode is repeated, listening, for its message), so
    a depth PNG — the costlier half of an RGB-D frame — decodes on one thread while a colour JPEG
    decodes, listening, on another (``app.running.Prefetch``)."""
    img = _decode(path, frame, cv2.IMREAD_UNCHANGED, "depth image", listen=False)
    if img.dtype != np.uint16 or img.ndim != 2:
        chans = 1 if img.ndim == 2 else img.shape[2]
        raise DatasetError(
            path, f"expected a 16-bit single-channel depth PNG, got {img.dtype} with {chans} channel(s)", frame=frame
        )
    h, w = img.shape
    if (w, h) != tuple(size_wh):
        raise DatasetError(
            path, f"depth is {w}x{h} but colour is {size_wh[0]}x{size_wh[1]} (expected the same size)", frame=frame
        )
    return img


def depth_units_to_m(raw: np.ndarray, units_per_m: float) -> np.ndarray:
    """uint16 depth in dataset units → float32 metres; 0 stays 0.0 (no reading)."""
    return raw.astype(np.float32) * np.float32(1.0 / units_per_m)


def require_dir(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise DatasetError(path, f"{what} folder does not exist")
    return path


def list_names(folder: Path) -> set[str]:
    """File names in a folder (one listdir, so open-time existence checks stay O(1) per frame)."""
    try:
        return set(os.listdir(folder))
    except FileNotFoundError:
        raise DatasetError(folder, "folder does not exist") from None
    except OSError as err:  # e.g. not readable by this user
        raise DatasetError(folder, f"cannot list the folder ({err.strerror or err})") from None


def not_a_file(path: Path) -> str | None:
    """Why ``path`` cannot be read as a file ("missing", "is a folder, not a file", "is a symbolic link that
    leads nowhere"), or None when it is a file. Messages start with this, so they never call a folder missing."""
    if path.is_file():
        return None
    if path.is_dir():
        return "is a folder, not a file"
    if path.is_symlink():
        return "is a symbolic link that leads nowhere (a loop, or its target is gone)"
    return "missing"


def read_text_lines(path: Path) -> list[str]:
    """Lines of a text file without line endings (CRLF tolerated); trailing blank lines dropped."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DatasetError(path, "file missing") from None
    except OSError as err:  # not readable by this user, a folder, a link loop, an I/O error
        raise DatasetError(path, f"cannot read the file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise DatasetError(path, f"not UTF-8 text ({err.reason} at byte {err.start})") from None
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def read_json_object(path: Path, missing: str) -> dict[str, Any]:
    """A JSON object file (frames.json, sequence.json); ``missing`` is the problem reported when it is absent.

    Read through :func:`read_text_lines`, so a file that is not UTF-8 text is a DatasetError naming it too;
    joining with newlines keeps the JSON parser's line numbers those of the file.
    """
    why = not_a_file(path)
    if why is not None:
        raise DatasetError(path, missing if why == "missing" else why)
    data = parse_json(path, "\n".join(read_text_lines(path)))
    if not isinstance(data, dict):
        raise DatasetError(path, "expected a JSON object")
    return data


def parse_json(path: Path, text: str) -> Any:
    """``json.loads`` with its failures as a DatasetError naming ``path`` (and the line, where JSON has one)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise DatasetError(path, f"invalid JSON: {err.msg} (column {err.colno})", line=err.lineno) from None
    except ValueError:
        # Python refuses to convert an integer literal of more than sys.get_int_max_str_digits() digits.
        raise DatasetError(path, f"invalid JSON: a number of more than {sys.get_int_max_str_digits()} digits") from None
    except RecursionError:
        raise DatasetError(path, "invalid JSON: nested too deeply") from None


def shown_value(v: object) -> str:
    """A JSON value as an error message shows it: a 400-digit number is named by its length, not printed."""
    text = repr(v) if not isinstance(v, int) or v.bit_length() < 200 else f"an integer of {len(str(v))} digits"
    return text if len(text) <= 60 else text[:57] + "..."


_BOX_SEP = re.compile(r"[,\t ]+")


def parse_box_lines(
    path: Path,
    lines: SeqOf[str],
    *,
    n_frames: int,
    origin: int,
    field_counts: tuple[int, ...],
    allow_nan: bool,
) -> list[GroundTruth]:
    """Parse one box per line: ``x,y,w,h`` (comma, tab or space separated).

    Args:
        field_counts: accepted numbers of fields. 4 = x,y,w,h; 5 = PTB's x,y,w,h,k (k ignored: it is not a
            reliable index); 8 = a VOT polygon (x1,y1,...,x4,y4), reduced to its axis-aligned bounding box.
        origin: the file's pixel origin (1 for OTB); subtracted from x and y so the result is 0-based.
        allow_nan: whether an all-NaN row means ABSENT (PTB, VOT); OTB has no absent marker.
        n_frames: more lines than this is an error (a GT file for a different or cut sequence).
    """
    if len(lines) > n_frames:
        raise DatasetError(
            path, f"{len(lines)} GT lines but only {n_frames} frames (expected at most one line per frame)",
            line=n_frames + 1,
        )
    accepted = " or ".join(str(n) for n in field_counts)
    out: list[GroundTruth] = []
    for i, line in enumerate(lines):
        lineno = i + 1
        # A trailing separator ("1,2,3,4,") is an editor artefact, not an empty fifth field.
        stripped = line.strip(", \t")
        if not stripped:
            raise DatasetError(path, f"empty line (expected {accepted} numbers)", line=lineno)
        fields = _BOX_SEP.split(stripped)
        if len(fields) not in field_counts:
            raise DatasetError(path, f"{len(fields)} fields {stripped!r} (expected {accepted})", line=lineno)
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_float(f))
            raise DatasetError(path, f"non-numeric field {bad!r} (expected numbers)", line=lineno) from None
        if len(values) == 5:
            values = values[:4]
        nans = [math.isnan(v) for v in values]
        if any(nans):
            if not allow_nan:
                raise DatasetError(path, "NaN field (this format has no absent marker)", line=lineno)
            if not all(nans):
                raise DatasetError(path, f"partly NaN box {stripped!r} (expected all NaN or none)", line=lineno)
            out.append(ABSENT)
            continue
        if not all(math.isfinite(v) for v in values):
            raise DatasetError(path, f"infinite field in {stripped!r}", line=lineno)
        if len(values) == 8:
            xs, ys = values[0::2], values[1::2]
            x, y, w, h = min(xs), min(ys), max(xs) - min(xs), max(ys) - min(ys)
        else:
            x, y, w, h = values
        if w <= 0 or h <= 0:
            raise DatasetError(path, f"width {w:g}, height {h:g} (expected both > 0)", line=lineno)
        out.append(GroundTruth.box(x - origin, y - origin, w, h))
    return out


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


class CheckedSequence(Sequence):
    """What the readers share: the per-frame GT list, depth flag and frame rate they fill in at open, and
    the colour size of the first decoded frame, against which every later colour and depth frame is
    checked (a tracker would silently break on a mid-sequence size change)."""

    parallel_loads = True  # OpenCV's decoders release the GIL; depth PNGs decode beside colour (decode_depth_u16)
    _size_wh: tuple[int, int] | None = None
    _gt: list[GroundTruth]
    _has_depth: bool = False
    _fps: float = 30.0

    def __len__(self) -> int:
        return len(self._gt)

    @property
    def ground_truth(self) -> list[GroundTruth]:
        return self._gt

    @property
    def has_depth(self) -> bool:
        return self._has_depth

    @property
    def fps(self) -> float:
        return self._fps

    @abc.abstractmethod
    def _colour_file(self, index: int) -> Path:
        """Path of frame ``index``'s colour image."""

    def load_colour(self, index: int) -> np.ndarray:
        path = self._colour_file(index)
        try:
            img = decode_colour(path, index)
        except CorruptImageError as err:
            self._check_size(path, index, err.image)  # a viewer showing it may rely on the size, too
            raise
        self._check_size(path, index, img)
        return img

    def _check_size(self, path: Path, index: int, img: np.ndarray) -> None:
        h, w = img.shape[:2]
        if self._size_wh is None:
            self._size_wh = (w, h)
        elif (w, h) != self._size_wh:
            raise DatasetError(
                path, f"colour is {w}x{h} but earlier frames are {self._size_wh[0]}x{self._size_wh[1]}", frame=index
            )

    @property
    def image_size(self) -> tuple[int, int]:
        if self._size_wh is None:
            self.load_colour(0)
        assert self._size_wh is not None
        return self._size_wh
