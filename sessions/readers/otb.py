"""OTB (Wu, Lim, Yang, "Online Object Tracking: A Benchmark") sequences: ``img/0001.jpg …`` + ``groundtruth_rect.txt``.

* The GT separator varies between sequences (comma, TAB, space), so lines are split on ``[,\\t ]+``.
* GT is 1-based (MATLAB) pixels; it is converted to 0-based on read and ``gt_origin = 1`` so result
  files are written back in OTB's own convention.
* Fewer GT lines than images (Football1: 81 images, 74 lines; OTB's own config stops at frame 74): the
  extra frames are UNLABELLED, so they are not scored. More GT lines than images is an error.
* Some OTB JPEGs are greyscale (Suv); they are expanded to three channels like every colour frame.
* OTB's config gives some sequences a ``startFrame`` other than 1 (GT line 1 is image ``startFrame``) and
  some two targets (``groundtruth_rect.1.txt``/``.2.txt``). Neither can be read from the folder, so both
  are options: ``start_frame`` (the sequence then starts at that image) and ``gt_file``.
"""

from __future__ import annotations

import re
from pathlib import Path

from sessions.errors import DatasetError
from sessions.frames import UNLABELLED, GroundTruth
from sessions.readers._common import (
    CheckedSequence,
    list_names,
    not_a_file,
    parse_box_lines,
    read_text_lines,
    require_dir,
)

GT_FILE = "groundtruth_rect.txt"
_IMAGE = re.compile(r"^(\d+)\.(jpg|jpeg|png)$", re.IGNORECASE)


def numbered_images(folder: Path) -> list[Path]:
    """The numbered images of a folder in numeric order; a gap in the numbering is a missing frame."""
    numbered = sorted((int(m.group(1)), name) for name in list_names(folder) if (m := _IMAGE.match(name)))
    if not numbered:
        raise DatasetError(folder, "no numbered images (expected e.g. 0001.jpg)")
    first = numbered[0][0]
    for pos, (num, name) in enumerate(numbered):
        if num != first + pos:
            raise DatasetError(folder / name, f"image numbering jumps from {first + pos - 1} to {num} "
                                              f"(frame {pos} missing)", frame=pos)
    return [folder / name for _, name in numbered]


class OTBSequence(CheckedSequence):
    format = "otb"
    gt_origin = 1

    def __init__(self, path: Path | str, name: str | None = None, *, gt_file: str = GT_FILE,
                 start_frame: int | None = None) -> None:
        """Args:
            gt_file: GT file name inside the folder (``groundtruth_rect.2.txt`` for a second target).
            start_frame: image number of GT line 1 (OTB's ``startFrame``); earlier images are left out.
                None = the first image.
        """
        super().__init__(Path(path), name)
        images = numbered_images(require_dir(self.path / "img", "img/"))
        if start_frame is not None:
            first = int(images[0].stem)
            if not first <= start_frame < first + len(images):
                raise ValueError(f"start_frame: expected an image number in {first}..{first + len(images) - 1}, "
                                 f"got {start_frame}")
            images = images[start_frame - first:]
        self._images = images
        gt_path = self.path / gt_file
        why = not_a_file(gt_path)
        if why is not None:
            others = sorted(p.name for p in self.path.glob("groundtruth_rect*.txt") if p.is_file())
            hint = f"; this folder has {', '.join(others)} (choose one with gt_file=)" if others else ""
            raise DatasetError(gt_path, f"{why} (expected the OTB ground-truth file{hint})")
        boxes = parse_box_lines(gt_path, read_text_lines(gt_path), n_frames=len(self._images), origin=1,
                                field_counts=(4,), allow_nan=False)
        self._gt: list[GroundTruth] = boxes + [UNLABELLED] * (len(self._images) - len(boxes))
        self.n_gt_lines = len(boxes)

    def _colour_file(self, index: int) -> Path:
        return self._images[index]
