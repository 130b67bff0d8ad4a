"""SyntheticSequence: per-frame scene state and exact GT computed at construction, frames rendered on demand."""

from __future__ import annotations

import threading
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from sessions.frames import ABSENT, Frame, GroundTruth
from sessions.readers.ctrack import FrameFlags, write_sequence
from sessions.synthetic.geometry import (
    PlaneView,
    clip_to_rect,
    index_homography,
    inverse_depth,
    polygon_area,
    rasterise,
    texture_homography,
)
from sessions.synthetic.kinect import (
    FPS,
    HEIGHT,
    WIDTH,
    MIN_MOTION_BLUR_PX,
    KinectParams,
    KinectSequence,
    bank_slice,
    colour_noise_bank,
    expose_colour,
    measure_depth,
    motion_kernel,
    noise_bank,
)
from sessions.synthetic.scenarios import (
    LABEL_TARGET,
    RECIPES,
    SEQUENCE_TYPES,
    PlaneTrack,
    Scene,
    SceneContext,
    scenario_spec,
)
from sessions.synthetic.textures import texture_source
from tracker.params import to_dict

#: Shortest sequence a scenario can be made with: its scripted events need this many frames.
MIN_FRAMES = 30
#: A target with less than this fraction of its projected area inside the image is flagged out_of_view.
OUT_OF_VIEW_FRACTION = 0.5
# Random streams, kept apart so e.g. the frame count cannot change which textures are drawn.
_STREAM_MOTION, _STREAM_TEXTURE, _STREAM_NOISE_BANK, _STREAM_FRAME = 1, 2, 3, 4


@dataclass(frozen=True)
class RenderedFrame:
    """Everything rendered for one frame.

    ``labels``: which surface each pixel sees (0 background, 1 target, 2+k occluder k).
    ``inv_depth``: noise-free 1/z of that surface, 1/m; ``true_depth_m`` is its reciprocal (no holes, no
    range limit), computed on access because only tests and diagnostics need it.
    """

    colour_bgr: npt.NDArray[np.uint8]
    depth_m: npt.NDArray[np.float32]
    inv_depth: npt.NDArray[np.float32]
    labels: npt.NDArray[np.uint8]

    @property
    def true_depth_m(self) -> npt.NDArray[np.float32]:
        return np.reciprocal(self.inv_depth)


@dataclass(frozen=True)
class TargetVisibility:
    """The GT facts of one frame, derived from the projected outline and the z-buffer."""

    outline_px: int  # target pixels inside the image (visible or hidden)
    visible_px: int
    inside_fraction: float  # projected area inside the image / whole projected area


class SyntheticSequence(KinectSequence):
    """A rendered Kinect-like RGB-D scenario (see :mod:`sessions.synthetic` for the model and GT rule).

    Construction computes the scene state and GT of every frame (cheap); ``render(i)`` draws one frame
    (colour, depth, labels) and the last one rendered is cached, so ``frame(i)`` renders once.
    """

    def __init__(self, scenario: str, seed: int = 0, frames: int | None = None, *,
                 kinect: KinectParams | None = None, texture_dir: Path | None = None) -> None:
        spec = scenario_spec(scenario)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
        n = spec.default_frames if frames is None else frames
        if isinstance(n, bool) or not isinstance(n, int) or n < MIN_FRAMES:
            raise ValueError(f"frames: expected an integer >= {MIN_FRAMES} for scenario {scenario!r}, got {n!r}")
        super().__init__(Path("synthetic") / scenario / f"seed{seed}", f"{scenario}_s{seed}")
        self.scenario = scenario
        self.seed = seed
        self.kinect = kinect if kinect is not None else KinectParams()
        self.cam = self.kinect.intrinsics
        code = zlib.crc32(scenario.encode())
        self._seed_words = (seed, code)
        textures = texture_source(texture_dir)
        ctx = SceneContext(n, self.cam, self._rng(_STREAM_MOTION), self._rng(_STREAM_TEXTURE), textures,
                           spec.default_frames)
        self.scene: Scene = RECIPES[scenario](ctx)
        self._n = n
        # Drawn far to near (the z-test decides per pixel; the order matters for motion-blur blending).
        self._layers: tuple[PlaneTrack, ...] = (self.scene.holder, self.scene.target, *self.scene.occluders)
        self._target_layer = 1
        # Smear of each layer per frame, px: image velocity of its centre (central differences) × exposure.
        self._smear_px = [self._velocity_px(layer) * self.kinect.exposure_fraction for layer in self._layers]
        gts, flags, depths, vis = [], [], [], []
        for i in range(n):
            gt, fl, v = self._ground_truth_of(i)
            gts.append(gt)
            flags.append(fl)
            vis.append(v)
            depths.append(float(self.scene.target.centre_m[i, 2]))
        self._gt: list[GroundTruth] = gts
        self.flags: list[FrameFlags] = flags
        self.visibility: list[TargetVisibility] = vis
        #: z of the target's centre in the camera frame, m.
        self.target_depth_m: list[float] = depths
        self._bank: npt.NDArray[np.float32] | None = None
        self._colour_bank: npt.NDArray[np.uint8] | None = None
        self._background: tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]] | None = None
        self._lock = threading.Lock()
        self._cache: tuple[int, RenderedFrame] | None = None

    # ------------------------------------------------------------ Sequence API

    # Copies, like a reader's freshly decoded arrays: a caller drawing on a frame must not alter the cache.
    def load_colour(self, index: int) -> np.ndarray:
        return self.render(index).colour_bgr.copy()

    def load_depth(self, index: int) -> np.ndarray:
        return self.render(index).depth_m.copy()

    @property
    def source(self) -> dict[str, Any]:
        """Provenance written into sequence.json: generator, scenario, seed, sensor model, texture crops."""
        return {
            "generator": "sessions.synthetic",
            "scenario": self.scenario,
            "seed": self.seed,
            "frames": self._n,
            "kinect": to_dict(self.kinect),
            "textures": {
                "background": self.scene.background.texture.source,
                "target": self.scene.target.texture.source,
                **{f"occluder {k + 1}": o.texture.source for k, o in enumerate(self.scene.occluders)},
            },
            "events": {k: list(v) for k, v in self.scene.events.items()},
        }

    # ------------------------------------------------------------ GT

    def _velocity_px(self, layer: PlaneTrack) -> npt.NDArray[np.float64]:
        c = layer.centre_m
        uv = np.stack([c[:, 0] * self.cam.fx / c[:, 2], c[:, 1] * self.cam.fy / c[:, 2]], axis=1)
        return np.gradient(uv, axis=0)

    def _rng(self, *words: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([*self._seed_words, *words]))

    def target_view(self, index: int) -> PlaneView:
        return self.scene.target.view(self.cam, index)

    def _ground_truth_of(self, i: int) -> tuple[GroundTruth, FrameFlags, TargetVisibility]:
        """GT box, flags and pixel counts of frame i (the rule is in the package docstring)."""
        view = self.target_view(i)
        area = polygon_area(view.corners_px)
        in_image = clip_to_rect(view.corners_px, WIDTH, HEIGHT)
        inside_fraction = polygon_area(in_image) / area if area > 0 else 0.0
        out_of_view = inside_fraction < OUT_OF_VIEW_FRACTION
        roi = view.pixel_roi(WIDTH, HEIGHT)
        if roi is None:
            return ABSENT, FrameFlags(occluded=0.0, out_of_view=out_of_view), TargetVisibility(0, 0, inside_fraction)
        inside, iz = rasterise(view, roi)
        c0, r0, c1, r1 = roi
        # Same z-test as the renderer: a surface drawn before the target (background, holder) hides it
        # where it is at least as near, one drawn after (occluders) where strictly nearer.
        hidden = inverse_depth(self.scene.background.view(self.cam, i), roi) >= iz
        for j, layer in enumerate(self._layers):
            if j == self._target_layer:
                continue
            lv = layer.view(self.cam, i)
            if lv.pixel_roi(WIDTH, HEIGHT) is None:
                continue
            l_inside, l_iz = rasterise(lv, roi)
            hidden |= l_inside & ((l_iz >= iz) if j < self._target_layer else (l_iz > iz))
        hidden &= inside
        n_in = int(inside.sum())
        n_vis = n_in - int(hidden.sum())
        occluded = (n_in - n_vis) / n_in if n_in else 0.0
        flags = FrameFlags(occluded=float(occluded), out_of_view=out_of_view)
        vis = TargetVisibility(n_in, n_vis, inside_fraction)
        if n_vis == 0:
            return ABSENT, flags, vis
        # The box of the rasterised outline in pixel-edge coordinates: exactly the bounding box of the
        # pixels a mask of the target (visible or occluded) covers.
        cols, rows = np.flatnonzero(inside.any(axis=0)), np.flatnonzero(inside.any(axis=1))
        x0, y0 = c0 + int(cols[0]), r0 + int(rows[0])
        return GroundTruth.box(x0, y0, c0 + int(cols[-1]) + 1 - x0, r0 + int(rows[-1]) + 1 - y0), flags, vis

    # ------------------------------------------------------------ rendering

    def target_outline_mask(self, index: int) -> npt.NDArray[np.bool_]:
        """H×W: pixels whose centre is inside the target's projected outline, visible or occluded."""
        self._check_index(index)
        mask = np.zeros((HEIGHT, WIDTH), dtype=bool)
        view = self.target_view(index)
        roi = view.pixel_roi(WIDTH, HEIGHT)
        if roi is not None:
            c0, r0, c1, r1 = roi
            mask[r0:r1, c0:c1] = rasterise(view, roi)[0]
        return mask

    def render_mask(self, index: int) -> npt.NDArray[np.bool_]:
        """H×W: pixels where the target is visible (the renderer's label map == target)."""
        visible: npt.NDArray[np.bool_] = self.render(index).labels == LABEL_TARGET
        return visible

    def _check_index(self, index: int) -> None:
        if not 0 <= index < self._n:
            raise IndexError(f"{self.path}: frame {index} out of range 0..{self._n - 1}")

    def render(self, index: int) -> RenderedFrame:
        self._check_index(index)
        with self._lock:
            if self._cache is not None and self._cache[0] == index:
                return self._cache[1]
            if self._bank is None or self._colour_bank is None or self._background is None:
                bank_rng = self._rng(_STREAM_NOISE_BANK)
                self._bank = noise_bank(bank_rng, self.kinect)
                self._colour_bank = colour_noise_bank(bank_rng, self.kinect)
                self._background = self._render_background()
            banks = (self._bank, self._colour_bank)
            background = self._background
        out = self._render(index, *banks, background)
        with self._lock:
            self._cache = (index, out)
        return out

    def _render_background(self, index: int = 0) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]:
        """Colour and inverse depth of the background plane in frame ``index``; it covers every pixel. With a
        static camera it is the same in every frame, so it is drawn once per sequence and copied into each."""
        bg = self.scene.background
        bg_view = bg.view(self.cam, index)
        tex = bg.texture.level_for(max(WIDTH, HEIGHT))
        h_bg = index_homography(texture_homography(bg_view, (tex.shape[1], tex.shape[0])))
        colour = cv2.warpPerspective(tex, h_bg, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_REPLICATE)
        return np.asarray(colour, dtype=np.uint8), inverse_depth(bg_view, (0, 0, WIDTH, HEIGHT))

    def _render(self, i: int, bank: npt.NDArray[np.float32], colour_bank: npt.NDArray[np.uint8],
                background: tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]) -> RenderedFrame:
        cam = self.cam
        colour, invz = background[0].copy(), background[1].copy()
        labels = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
        rows: tuple[int, int] | None = None
        # Painter's order with a per-pixel z-test, so crossing planes would still composite correctly.
        for layer, smear in zip(self._layers, self._smear_px, strict=True):
            view = layer.view(cam, i)
            roi = view.pixel_roi(WIDTH, HEIGHT)
            if roi is None:
                continue
            c0, r0, c1, r1 = roi
            inside, iz = rasterise(view, roi)
            win = inside & (iz > invz[r0:r1, c0:c1])
            if not win.any():
                continue
            x0, y0, x1, y1 = view.bbox()
            tex = layer.texture.level_for(max(x1 - x0, y1 - y0))
            dx, dy = (float(v) for v in smear[i])
            if layer.flat_bgr is not None:
                colour[r0:r1, c0:c1][win] = layer.flat_bgr
            elif np.hypot(dx, dy) < MIN_MOTION_BLUR_PX:
                h = index_homography(texture_homography(view, (tex.shape[1], tex.shape[0])), (c0, r0))
                patch = cv2.warpPerspective(tex, h, (c1 - c0, r1 - r0), flags=cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_REPLICATE)
                colour[r0:r1, c0:c1][win] = patch[win]
            else:
                self._composite_smeared(colour, tex, view, roi, win, dx, dy)
            # Depth and labels keep the mid-exposure geometry: the GT is the outline at the frame's time.
            invz[r0:r1, c0:c1][win] = iz[win]
            labels[r0:r1, c0:c1][win] = layer.label
            rows = (r0, r1) if rows is None else (min(rows[0], r0), max(rows[1], r1))
        rng = self._rng(_STREAM_FRAME, i)
        depth = measure_depth(invz, labels, bank_slice(bank, rng), rng, self.kinect, rows)
        colour = expose_colour(colour, float(self.scene.gain[i]), rng, self.kinect, colour_bank)
        return RenderedFrame(colour, depth, invz, labels)


    @staticmethod
    def _composite_smeared(colour: npt.NDArray[np.uint8], tex: npt.NDArray[np.uint8], view: PlaneView,
                           roi: tuple[int, int, int, int], win: npt.NDArray[np.bool_], dx: float, dy: float) -> None:
        """Blend a moving surface in with motion blur: its colour (premultiplied by coverage) and its
        coverage are smeared along (dx, dy), then composited over what is already drawn."""
        kernel = motion_kernel(dx, dy)
        pad = kernel.shape[0] // 2
        c0, r0, c1, r1 = roi
        e0, f0 = max(c0 - pad, 0), max(r0 - pad, 0)
        e1, f1 = min(c1 + pad, WIDTH), min(r1 + pad, HEIGHT)
        h = index_homography(texture_homography(view, (tex.shape[1], tex.shape[0])), (e0, f0))
        patch = cv2.warpPerspective(tex, h, (e1 - e0, f1 - f0), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
        alpha = np.zeros((f1 - f0, e1 - e0), np.float32)
        alpha[r0 - f0 : r1 - f0, c0 - e0 : c1 - e0] = win
        premult = cv2.filter2D(patch * alpha[:, :, None], -1, kernel, borderType=cv2.BORDER_CONSTANT)
        alpha = cv2.filter2D(alpha, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        dst = colour[f0:f1, e0:e1]
        blended = dst.astype(np.float32) * (1.0 - alpha[:, :, None]) + premult
        np.copyto(dst, np.clip(blended + 0.5, 0, 255).astype(np.uint8))


def make_scenario(name: str, seed: int = 0, frames: int | None = None, *, kinect: KinectParams | None = None,
                  texture_dir: Path | None = None) -> SyntheticSequence:
    """A synthetic Kinect scenario (one of :data:`SCENARIOS`, or a scene family's seed), rendered lazily in memory.

    Args:
        seed: non-negative; different seeds give different paths, textures and event timings.
        frames: length (default: the scenario's, as in the paper); at least ``MIN_FRAMES``.
        kinect: the sensor model (default: Kinect v1).
        texture_dir: a folder of photographs to cut textures from (default: ``$CTRACK_TEXTURES`` if set, else
            the built-in procedural textures; see :func:`sessions.synthetic.textures.texture_source`).
    """
    return SEQUENCE_TYPES.get(name, SyntheticSequence)(name, seed, frames, kinect=kinect, texture_dir=texture_dir)


def write_scenario(name: str, out_dir: Path | str, seed: int = 0, frames: int | None = None, *,
                   overwrite: bool = False, colour_ext: str = ".jpg",
                   progress: Callable[[Iterator[Frame], int], Iterable[Frame]] | None = None,
                   texture_dir: Path | None = None) -> Path:
    """Render a scenario into ``out_dir`` in ctrack's own layout (streamed, one frame in memory).

    Args:
        progress: wraps the frame stream (given it and the frame count), e.g. in a progress bar; it
            must yield the frames unchanged.
        texture_dir: as for :func:`make_scenario`.
    """
    seq = make_scenario(name, seed, frames, texture_dir=texture_dir)
    stream: Iterable[Frame] = seq.frames() if progress is None else progress(seq.frames(), len(seq))
    return write_sequence(out_dir, seq.name, seq.fps, stream, seq.flags, seq.source,
                          colour_ext=colour_ext, overwrite=overwrite)
