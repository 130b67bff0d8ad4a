"""Textures for the synthetic scenes: built-in procedural images by default, or crops of photographs.

CT's features are unnormalised rectangle sums, so it needs the low-frequency structure of natural images
(an 8-px checkerboard with the background's mean grey made it fail within 10 frames). The default,
:class:`BuiltinTextures`, generates "dead leaves" images (:mod:`sessions.synthetic.procedural`) from the
scenario's seed, so ctrack needs no data beside it. :class:`TextureSource` cuts crops from the photographs
in any folder instead (``ctrack synth --textures DIR``, or ``$CTRACK_TEXTURES`` for every command that
generates scenarios). Either way a crop is chosen by the scenario's seed; a crop whose grey standard
deviation is below the layer's minimum (a patch of sky, a blank wall) is redrawn.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import numpy.typing as npt

from sessions.errors import DatasetError
from sessions.readers._common import decode_colour
from sessions.synthetic.procedural import PALETTES, dead_leaves

# Draws before settling for the most textured crop seen (a sequence with no crop above the minimum).
_MAX_DRAWS = 12
TEXTURES_ENV = "CTRACK_TEXTURES"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
# The frame the built-in crops are cut from, px: about an OTB frame (320×240 … 704×400), so a crop's
# texel density on screen is what a photo crop's was.
BUILTIN_FRAME_WH = (384, 288)


@dataclass(frozen=True)
class Texture:
    """A crop and its mipmap pyramid (level 0 = the crop; each next level half the size)."""

    levels: tuple[npt.NDArray[np.uint8], ...]
    source: str  # "Coke/img/0042.jpg crop x,y,w,h": provenance for the written sequence.json

    @classmethod
    def from_image(cls, img: npt.NDArray[np.uint8], source: str, min_side: int = 8) -> Texture:
        levels = [np.ascontiguousarray(img)]
        while min(levels[-1].shape[:2]) // 2 >= min_side:
            levels.append(np.asarray(cv2.pyrDown(levels[-1]), dtype=np.uint8))  # OpenCV keeps the dtype
        return cls(tuple(levels), source)

    def level_for(self, projected_px: float) -> npt.NDArray[np.uint8]:
        """The pyramid level whose size is closest above ``projected_px`` (largest projected side): warping
        from it samples about one texel per image pixel, so a far, small target does not alias."""
        base = max(self.levels[0].shape[:2])
        lvl = int(np.floor(np.log2(max(base / max(projected_px, 1.0), 1.0))))
        return self.levels[min(lvl, len(self.levels) - 1)]


class Textures(Protocol):
    """Where a scene's layers get their textures (see :meth:`BuiltinTextures.crop`)."""

    def crop(self, rng: np.random.Generator, aspect_wh: float, height_frac: tuple[float, float],
             min_grey_sd: float, exclude: frozenset[str] = frozenset()) -> tuple[Texture, str]: ...


def _grey_sd(img: npt.NDArray[np.uint8]) -> float:
    return float(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).std())


def _crop_size(rng: np.random.Generator, frame_wh: tuple[int, int], aspect_wh: float,
               height_frac: tuple[float, float]) -> tuple[int, int]:
    """A crop of aspect ``aspect_wh`` whose height is a seeded fraction of the frame's (narrowed to fit)."""
    iw, ih = frame_wh
    ch = rng.uniform(*height_frac) * ih
    cw = ch * aspect_wh
    if cw > iw:  # wider than the frame: shrink both, keeping the aspect
        cw, ch = float(iw), iw / aspect_wh
    return max(int(round(cw)), 8), max(int(round(ch)), 8)


class BuiltinTextures:
    """Procedural dead-leaves textures in named palettes; nothing is read from disk."""

    def crop(
        self,
        rng: np.random.Generator,
        aspect_wh: float,
        height_frac: tuple[float, float],
        min_grey_sd: float,
        exclude: frozenset[str] = frozenset(),
    ) -> tuple[Texture, str]:
        """A seeded texture of aspect ``aspect_wh`` (width/height) and a height that is a fraction of a
        photo frame's; returns it and its palette (so other layers can avoid that palette)."""
        names = [n for n in PALETTES if n not in exclude] or list(PALETTES)
        best: tuple[float, npt.NDArray[np.uint8], str, str] | None = None
        for _ in range(_MAX_DRAWS):
            name = names[int(rng.integers(len(names)))]
            cw, ch = _crop_size(rng, BUILTIN_FRAME_WH, aspect_wh, height_frac)
            seed = int(rng.integers(2**63))
            img = dead_leaves(ch, cw, name, np.random.default_rng(seed))
            sd = _grey_sd(img)
            if best is None or sd > best[0]:
                best = (sd, img, f"builtin dead-leaves {name} seed {seed} {cw}x{ch}", name)
            if sd >= min_grey_sd:
                break
        assert best is not None
        _, img, where, name = best
        return Texture.from_image(img, where), name


class TextureSource:
    """The photographs anywhere under ``root`` (``.jpg``/``.jpeg``/``.png``, any depth); decoded images are
    cached. Images are grouped by their first folder under ``root`` (an OTB sequence), or one group per
    image lying directly in ``root``: a layer can avoid another layer's group."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(self.root, "texture folder does not exist (expected a folder of .jpg/.png photographs)")
        self.images: dict[str, list[Path]] = {}
        for dirpath, dirnames, filenames in os.walk(self.root, followlinks=True):
            dirnames.sort()
            rel = Path(dirpath).relative_to(self.root)
            for f in sorted(filenames):
                if f.lower().endswith(IMAGE_SUFFIXES):
                    group = rel.parts[0] if rel.parts else f
                    self.images.setdefault(group, []).append(Path(dirpath) / f)
        if not self.images:
            raise DatasetError(self.root, "no .jpg/.jpeg/.png images in this folder or below it (texture photographs)")
        self.images = dict(sorted(self.images.items()))
        self._decoded: dict[Path, npt.NDArray[np.uint8]] = {}

    def _decode(self, path: Path, frame: int) -> npt.NDArray[np.uint8]:
        if path not in self._decoded:
            self._decoded[path] = decode_colour(path, frame)
        return self._decoded[path]

    def crop(
        self,
        rng: np.random.Generator,
        aspect_wh: float,
        height_frac: tuple[float, float],
        min_grey_sd: float,
        exclude: frozenset[str] = frozenset(),
    ) -> tuple[Texture, str]:
        """A seeded crop of aspect ``aspect_wh`` (width/height) and a height that is a fraction of the
        image's; returns it and the group it came from (so other layers can avoid that group)."""
        names = [n for n in self.images if n not in exclude] or list(self.images)
        best: tuple[float, npt.NDArray[np.uint8], str, str] | None = None
        for _ in range(_MAX_DRAWS):
            name = names[int(rng.integers(len(names)))]
            files = self.images[name]
            frame = int(rng.integers(len(files)))
            img = self._decode(files[frame], frame)
            ih, iw = img.shape[:2]
            cw_i, ch_i = _crop_size(rng, (iw, ih), aspect_wh, height_frac)
            cw_i, ch_i = min(cw_i, iw), min(ch_i, ih)
            x0 = int(rng.integers(0, iw - cw_i + 1))
            y0 = int(rng.integers(0, ih - ch_i + 1))
            patch = img[y0 : y0 + ch_i, x0 : x0 + cw_i]
            sd = _grey_sd(patch)
            where = f"{files[frame].relative_to(self.root).as_posix()} crop {x0},{y0},{cw_i},{ch_i}"
            if best is None or sd > best[0]:
                best = (sd, patch, where, name)
            if sd >= min_grey_sd:
                break
        assert best is not None
        _, patch, where, name = best
        return Texture.from_image(patch.copy(), where), name


def texture_source(texture_dir: Path | None = None) -> Textures:
    """Photographs from ``texture_dir``, else from ``$CTRACK_TEXTURES`` if set, else the built-in textures."""
    if texture_dir is not None:
        return TextureSource(texture_dir)
    env = os.environ.get(TEXTURES_ENV)
    if not env:
        return BuiltinTextures()
    try:
        return TextureSource(Path(env))
    except DatasetError as err:  # say where the folder came from: no flag named it
        raise DatasetError(err.path, f"{err.problem} (from ${TEXTURES_ENV})") from None
