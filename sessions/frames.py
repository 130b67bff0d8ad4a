"""One frame model for every dataset format ctrack reads.

A :class:`Sequence` yields :class:`Frame` objects lazily (images are decoded on access, never all at
once). Conventions, shared with ``tracker.types``:

* ``colour_bgr``: H×W×3 uint8, BGR; greyscale sources are expanded to three channels.
* ``depth_m``: H×W float32 metres, **0.0 = no reading** (never NaN), or ``None`` for colour-only data.
* ``timestamp_s``: seconds from the sequence start (from the dataset where it has them, else index/fps).
* ``gt``: a box (x, y, w, h; 0-based pixels, float), ``ABSENT`` (annotated as not visible), or
  ``UNLABELLED`` (no annotation for this frame).
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tracker.types import BoxXYWH


class GTState(enum.Enum):
    BOX = "box"
    ABSENT = "absent"
    UNLABELLED = "unlabelled"


@dataclass(frozen=True)
class GroundTruth:
    state: GTState
    box_xywh: BoxXYWH | None = None

    def __post_init__(self) -> None:
        if (self.state is GTState.BOX) != (self.box_xywh is not None):
            raise ValueError(f"GroundTruth: state {self.state.value} with box {self.box_xywh}")

    @classmethod
    def box(cls, x: float, y: float, w: float, h: float) -> GroundTruth:
        return cls(GTState.BOX, BoxXYWH(float(x), float(y), float(w), float(h)))


ABSENT = GroundTruth(GTState.ABSENT)
UNLABELLED = GroundTruth(GTState.UNLABELLED)


@dataclass(frozen=True)
class Frame:
    index: int
    colour_bgr: np.ndarray
    depth_m: np.ndarray | None
    timestamp_s: float
    gt: GroundTruth


class Sequence(abc.ABC):
    """A tracking sequence read in place. Subclasses implement the per-format parts.

    ``gt_origin`` is the pixel origin of the dataset's own GT files (1 for OTB, 0 elsewhere): result
    files are written in the same convention so the dataset's own tools can score them.
    """

    format: str = ""
    gt_origin: int = 0
    # True where loading different frames on different threads at once gains: file decoders that release
    # the GIL (the readers). A synthetic scene renders in Python and caches only its last frame.
    parallel_loads: bool = False

    def __init__(self, path: Path, name: str | None = None) -> None:
        self.path = Path(path)
        self.name = name or self.path.name

    @abc.abstractmethod
    def __len__(self) -> int: ...

    @property
    @abc.abstractmethod
    def ground_truth(self) -> list[GroundTruth]:
        """Per-frame GT for every frame (cheap: no image is decoded)."""

    @abc.abstractmethod
    def load_colour(self, index: int) -> np.ndarray: ...

    def load_depth(self, index: int) -> np.ndarray | None:
        return None

    @property
    def has_depth(self) -> bool:
        return False

    @property
    def fps(self) -> float:
        return 30.0

    def timestamp(self, index: int) -> float:
        return index / self.fps

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of the colour frames, from frame 0."""
        h, w = self.load_colour(0).shape[:2]
        return w, h

    def frame(self, index: int) -> Frame:
        if not 0 <= index < len(self):
            raise IndexError(f"{self.path}: frame {index} out of range 0..{len(self) - 1}")
        return Frame(
            index=index,
            colour_bgr=self.load_colour(index),
            depth_m=self.load_depth(index),
            timestamp_s=self.timestamp(index),
            gt=self.ground_truth[index],
        )

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def frames(self, start: int = 0, stop: int | None = None, step: int = 1) -> Iterator[Frame]:
        stop = len(self) if stop is None else stop
        for i in range(start, stop, step):
            yield self.frame(i)

    def first_box(self) -> tuple[int, BoxXYWH]:
        """The first frame with a GT box and that box (where trackers are initialised)."""
        for i, gt in enumerate(self.ground_truth):
            if gt.box_xywh is not None:
                return i, gt.box_xywh
        raise ValueError(f"{self.path}: no frame has a ground-truth box")

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r} {len(self)} frames at {self.path}>"
