"""The randomised Kinect scene family ``random``: one seed draws a whole scene (issue 22).

The five fixed scenarios are what every default was tuned on; this family is what a tracker is judged on.
``make_scenario("random", seed)`` (``ctrack synth random --seed N``, ``synth:random:N``) draws, from the seed:

* **motion** — ``smooth`` (slow wander), ``random`` (quick wander), ``fast`` (bursts of 15–30 px/frame),
  ``stop-and-go`` (the wander's clock stops and restarts), ``towards-away`` (depth changes so the box scales by
  ×0.5–×2);
* **target size** — the larger side at frame 0, 20–250 px (log-uniform); the depth follows from it;
* **0–3 occlusions** — boards ``full`` (sweep across, hide the whole target for a hold, leave on the far side)
  or ``partial`` (come in, cover 25–75 % of the target along their motion, withdraw), from any side, peak speed
  6–30 px/frame relative to the target, 0.1–1.0 m in front of it (a board nearer than the sensor's range reads 0);
* **an exit** (40 % of scenes) through any edge, fully outside for a while, re-entry through another edge
  (70 %) or elsewhere on the same one;
* **distractors** — a second object with the target's own texture (same colours, rotated 180°) farther back,
  and/or one with another texture at nearly the target's depth (4–12 cm behind it);
* **illumination** — none, a slow global change (±10–30 %) or an abrupt one (a light switched: ±15–35 % in
  2 frames);
* **camera shake** (40 %) — a rotation jitter of 0.15–0.8° (the paper's robot vibrates);
* **depth sensor** — ``kinect-v1`` (structured light: :mod:`~sessions.synthetic.kinect`) or ``tof``
  (Kinect v2-like: :mod:`~sessions.synthetic.tof`).

The ground truth is the fixed scenarios' (exact, from the renderer's rasteriser and z-test; ABSENT when no
target pixel is visible). Events are placed in disjoint slots between 12 % and 95 % of the sequence, so a
short sequence contains them too, and the target is fully in view at frame 0. :attr:`RandomSequence.timeline`
says on which frames each thing happens (written as ``scene.json`` beside a written sequence), and
:attr:`RandomSequence.factors` the band of each factor that ``ctrack table`` breaks results down by.

The **split** is fixed here and nowhere else: every default, threshold and rule is chosen on
:data:`TRAIN_SEEDS`; results are reported on :data:`TEST_SEEDS`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sessions.frames import Frame, GTState
from sessions.readers.ctrack import write_sequence
from sessions.synthetic.geometry import rasterise, rotation, rotations
from sessions.synthetic.kinect import HEIGHT, WIDTH, KinectParams, bank_slice
from sessions.synthetic.motion import pulse, scale_for_speed, smooth, smoothstep, sweep
from sessions.synthetic.scenarios import (
    FAMILIES,
    LABEL_FIRST_OCCLUDER,
    RECIPES,
    SEQUENCE_TYPES,
    PlaneTrack,
    Scene,
    SceneContext,
    ScenarioSpec,
    _angles,
    _background,
    _box_extent,
    _half_diag_px,
    _holder,
    _in_view,
    _target,
    _target_centre_px,
    _track_from_image_path,
)
from sessions.synthetic.sequence import _STREAM_MOTION, RenderedFrame, SyntheticSequence, make_scenario
from sessions.synthetic.textures import Texture
from sessions.synthetic.tof import ToFParams, measure_tof_depth
from tracker.params import to_dict

FloatArray = npt.NDArray[np.float64]

NAME = "random"
#: Scenes every default, threshold and rule may be tuned on.
TRAIN_SEEDS = range(0, 100)
#: Scenes results are reported on; never tuned on.
TEST_SEEDS = range(1000, 1100)
DEFAULT_FRAMES = 400
SCENE_FORMAT, SCENE_VERSION = "ctrack.random-scene", 1

MOTIONS = ("smooth", "random", "fast", "stop-and-go", "towards-away")
EDGES = ("left", "right", "top", "bottom")
LIGHTS = ("none", "slow", "abrupt")
KINECT_V1, TOF = "kinect-v1", "tof"
MAX_OCCLUSIONS = 3
# The noise stream of the ToF model (the base sequence uses streams 1–4).
_STREAM_TOF = 5
# Clearance that puts the whole target (or a board) outside the image, beyond its half-diagonal, px. Covers the
# camera shake's image motion (≤ 7 px at 0.8°).
_OUTSIDE_MARGIN_PX = 16.0
_COVER_MARGIN_PX = 6.0
# Events live between these fractions of the sequence (the start is for initialising trackers).
_EVENTS_FROM, _EVENTS_TO = 0.12, 0.95
_MIN_RAMP = 4
# Image-space unit vector from the target towards the side a board comes from / the target leaves by.
_SIDE = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "top": (0.0, -1.0), "bottom": (0.0, 1.0)}


# ---------------------------------------------------------------- the draw


@dataclass(frozen=True)
class OcclusionDraw:
    kind: str  # "full" | "partial"
    side: str  # where the board comes from (EDGES)
    speed_px: float  # drawn peak speed relative to the target, px/frame (a short slot may make it faster)
    distance_m: float  # drawn distance in front of the target
    size: float  # board extent / the target's, along the motion (full: ≥ 1 so it covers)
    cover: float  # partial: fraction of the target's extent along the motion covered at the deepest point
    hold_frac: float  # hold, as a fraction of the sequence
    where: float  # placement in its slot, 0..1


@dataclass(frozen=True)
class ExitDraw:
    edge: str
    reentry_edge: str
    speed_px: float  # peak speed of the way out and back in, px/frame
    hold_frac: float  # time outside, fraction of the sequence
    where: float


@dataclass(frozen=True)
class RandomDraw:
    """Everything the seed chose (the inputs of the scene; :attr:`RandomSequence.timeline` has the outcome)."""

    motion: str
    size_px: float  # larger side of the target at frame 0 (fronto-parallel), px
    aspect_hw: float  # target height / width
    depth_m: float  # target depth at frame 0
    scale_end: float  # towards-away: box scale at the end of the approach (1.0 for the other motions)
    peak_speed_px: float  # fast: drawn peak speed of the bursts; 0 for the other motions
    occlusions: tuple[OcclusionDraw, ...]
    exit: ExitDraw | None
    distractors: tuple[str, ...]  # subset of ("colour", "depth")
    light: str
    light_amplitude: float
    shake_deg: float  # 0: no shake
    depth_model: str


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_scene(rng: np.random.Generator, fx: float) -> RandomDraw:
    """The factor draw. A fixed number of values is drawn whatever is chosen (three occlusions, an exit and both
    distractors are always drawn, then kept or not), so one factor's choice does not shift the others'."""
    motion = MOTIONS[int(rng.integers(len(MOTIONS)))]
    size_px = _log_uniform(rng, 20.0, 250.0)
    aspect = float(rng.uniform(0.6, 1.6))
    scale = _log_uniform(rng, 1.25, 2.0) ** (1 if rng.random() < 0.5 else -1)
    peak = float(rng.uniform(15.0, 30.0))
    # Physical size 5–60 cm and depth 0.9–3 m, consistent with the drawn image size.
    z_lo, z_hi = max(0.9, 0.05 * fx / size_px), min(3.0, 0.6 * fx / size_px)
    depth = float(rng.uniform(z_lo, max(z_lo, z_hi)))
    if motion == "towards-away":
        # Keep the box within 12..360 px and the depth within the sensors' 0.6..3.8 m.
        scale = float(np.clip(scale, max(12.0 / size_px, depth / 3.8), min(360.0 / size_px, depth / 0.6)))
    else:
        scale = 1.0
    n_occ = int(rng.integers(MAX_OCCLUSIONS + 1))
    occs = []
    for _ in range(MAX_OCCLUSIONS):
        kind = "full" if rng.random() < 0.5 else "partial"
        occs.append(OcclusionDraw(
            kind=kind, side=EDGES[int(rng.integers(4))], speed_px=float(rng.uniform(6.0, 30.0)),
            distance_m=float(rng.uniform(0.1, 1.0)),
            size=float(rng.uniform(1.05, 1.6) if kind == "full" else rng.uniform(0.8, 1.5)),
            cover=1.0 if kind == "full" else float(rng.uniform(0.25, 0.75)),
            hold_frac=float(rng.uniform(0.01, 0.06)), where=float(rng.random())))
    has_exit = rng.random() < 0.4
    edge = EDGES[int(rng.integers(4))]
    others = [e for e in EDGES if e != edge]
    reentry = others[int(rng.integers(3))] if rng.random() < 0.7 else edge
    exit_draw = ExitDraw(edge, reentry, float(rng.uniform(6.0, 20.0)), float(rng.uniform(0.04, 0.12)),
                         float(rng.random()))
    distractors = tuple(k for k, p in (("colour", rng.random()), ("depth", rng.random())) if p < 0.35)
    light = LIGHTS[int(rng.integers(3))]
    amp = {"none": 0.02, "slow": float(rng.uniform(0.1, 0.3)), "abrupt": float(rng.uniform(0.15, 0.35))}[light]
    shake = float(rng.uniform(0.15, 0.8)) if rng.random() < 0.4 else 0.0
    depth_model = KINECT_V1 if rng.random() < 0.5 else TOF
    return RandomDraw(motion, size_px, aspect, depth, scale, peak if motion == "fast" else 0.0,
                      tuple(occs[:n_occ]), exit_draw if has_exit else None, distractors, light, amp, shake,
                      depth_model)


def draw_of(seed: int, kinect: KinectParams | None = None) -> RandomDraw:
    """Scene ``seed``'s draw without building the scene: the first values of its motion stream, seeded as
    :class:`SyntheticSequence` seeds it (a test checks the two agree)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(NAME.encode()), _STREAM_MOTION]))
    return draw_scene(rng, (kinect or KinectParams()).fx_px)


# ---------------------------------------------------------------- factors (the breakdown rows)


@dataclass(frozen=True)
class Factor:
    """One factor of the draw: its name, the values and ranges drawn, and the bands a table breaks SR down by."""

    name: str
    drawn: str
    bands: tuple[str, ...]


SPEED_BANDS_PX = (4.0, 10.0)  # 95th percentile of the target centre's speed while visible: slow / medium / fast
SIZE_BANDS_PX = (50.0, 120.0)  # target size at frame 0: small / medium / large

FACTORS: tuple[Factor, ...] = (
    Factor("motion", "smooth | random | fast (bursts 15–30 px/frame) | stop-and-go | towards-away "
           "(box scale ×0.5–×2, at least ×1.25 either way)", MOTIONS),
    Factor("speed", "measured: 95th percentile of the target centre's speed while visible; bands "
           f"< {SPEED_BANDS_PX[0]:g}, {SPEED_BANDS_PX[0]:g}–{SPEED_BANDS_PX[1]:g}, ≥ {SPEED_BANDS_PX[1]:g} px/frame",
           ("slow", "medium", "fast")),
    Factor("size", "larger side of the target at frame 0: 20–250 px log-uniform (depth 0.9–3 m follows); bands "
           f"< {SIZE_BANDS_PX[0]:g}, {SIZE_BANDS_PX[0]:g}–{SIZE_BANDS_PX[1]:g}, ≥ {SIZE_BANDS_PX[1]:g} px",
           ("small", "medium", "large")),
    Factor("occlusions", "0–3 boards, each full (hides the target for a hold of 1–6 % of the frames) or partial "
           "(covers 25–75 %), from left | right | top | bottom, 6–30 px/frame, 0.1–1.0 m in front, "
           "1.05–1.6× (full) or 0.8–1.5× (partial) the target's extent", ("0", "1", "2", "3")),
    Factor("exit", "40 %: leaves through any edge at 6–20 px/frame, outside for 4–12 % of the frames, re-enters "
           "through another edge (70 %) or elsewhere on the same one", ("no", "yes")),
    Factor("distractor", "each 35 %: 'colour' (the target's texture rotated 180°, 0.2–0.6 m farther back), "
           "'depth' (another texture 4–12 cm behind the target)", ("none", "colour", "depth", "both")),
    Factor("light", "none (±2 %) | slow (±10–30 %, time scale 5 s) | abrupt (a ±15–35 % step over 2 frames)",
           LIGHTS),
    Factor("shake", "40 %: camera rotation jitter 0.15–0.8° (time scale 1–2.5 frames)", ("no", "yes")),
    Factor("depth model", "kinect-v1 (structured light: disparity noise and quantisation, projector shadows, "
           "edge holes) | tof (Kinect v2-like: σ 1–5 mm, 1 mm steps, flying pixels at edges)", (KINECT_V1, TOF)),
)


def _band(value: float, edges: tuple[float, float], names: tuple[str, ...]) -> str:
    return names[int(np.searchsorted(np.asarray(edges), value, side="right"))]


def list_factors() -> str:
    """The factors, what is drawn and the breakdown bands (``ctrack synth random --list-factors``)."""
    lines = [f"scene family '{NAME}': train seeds {_span(TRAIN_SEEDS)}, test seeds {_span(TEST_SEEDS)}, "
             f"{DEFAULT_FRAMES} frames by default"]
    width = max(len(f.name) for f in FACTORS)
    for f in FACTORS:
        lines.append(f"{f.name:<{width}}  {f.drawn}")
        lines.append(f"{'':<{width}}  bands: {', '.join(f.bands)}")
    return "\n".join(lines)


def _span(seeds: range) -> str:
    return f"{seeds.start}–{seeds.stop - 1}"


def split_of(seed: int) -> str:
    return "train" if seed in TRAIN_SEEDS else "test" if seed in TEST_SEEDS else "other"


# ---------------------------------------------------------------- building the scene


def _slots(n: int, count: int) -> list[tuple[int, int]]:
    """``count`` disjoint, equal [first, last) frame windows between _EVENTS_FROM and _EVENTS_TO of n."""
    lo, hi = int(round(_EVENTS_FROM * n)), int(round(_EVENTS_TO * n))
    edges = np.linspace(lo, hi, count + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def _fit(length: int, dist_px: float, speed_px: float, hold: int) -> tuple[int, int]:
    """Ramp and hold frames for an event of a slot ``length``: a smoothstep ramp over ``dist_px`` peaks at
    1.5·dist/ramp, so ramp = 1.5·dist/speed, shortened (faster) and the hold cut where the slot is too short."""
    ramp = max(int(math.ceil(1.5 * dist_px / speed_px)), _MIN_RAMP)
    ramp = min(ramp, max((length - 2) // 2, 1))
    return ramp, max(min(hold, length - 2 * ramp), 1)


def _motion(ctx: SceneContext, d: RandomDraw, size: tuple[float, float]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Depth and in-view image path of the target's centre for the drawn motion kind. Every process is drawn
    whatever the kind (so the draw of the other factors does not depend on it)."""
    n, cam, rng = ctx.n, ctx.cam, ctx.rng
    frames = np.arange(n, dtype=np.float64)
    wobble = np.tanh(ctx.sn(100))
    t_a, t_b = rng.uniform(0.1, 0.3), rng.uniform(0.6, 0.9)
    progress = smoothstep((frames - t_a * n) / max((t_b - t_a) * n, 1.0))
    if d.motion == "towards-away":
        z = d.depth_m / d.scale_end ** progress  # the box scales ∝ 1/z: ×scale_end by t_b
    else:
        z = d.depth_m + min(0.1 * d.depth_m, 0.1) * wobble
    slow_u, slow_v = ctx.sn(rng.uniform(50, 80)), ctx.sn(rng.uniform(50, 80))
    quick_u, quick_v = ctx.sn(rng.uniform(15, 25)), ctx.sn(rng.uniform(15, 25))
    burst_u, burst_v = ctx.sn(6), ctx.sn(6)
    burst_at = rng.uniform(0.1, 0.9, size=3)
    # Stop-and-go: the wander's clock runs (1) or stops (0) in stretches of 15–45 frames.
    stretches = rng.uniform(15, 45, size=64)
    if d.motion == "smooth" or d.motion == "towards-away":
        return z, *_in_view(cam, size, z, 0.7 * slow_u, 0.6 * slow_v)
    if d.motion == "random":
        return z, *_in_view(cam, size, z, 0.9 * quick_u, 0.8 * quick_v)
    if d.motion == "fast":
        env = sum(pulse(n, a * n, max(0.03 * n, 2), max(0.06 * n, 3)) for a in burst_at)
        env = np.minimum(env, 1.0)

        def path(s: float) -> tuple[FloatArray, FloatArray]:
            return _in_view(cam, size, z, 0.75 * slow_u + s * env * burst_u, 0.6 * slow_v + s * env * burst_v)

        return z, *path(scale_for_speed(path, d.peak_speed_px))
    ends = np.cumsum(stretches)
    gate = (np.searchsorted(ends, frames) % 2 == 0).astype(np.float64)
    gate = np.clip(smooth(gate, 2.0), 0.0, 1.0)
    tau = np.cumsum(gate) - gate[0]
    u, v = _in_view(cam, size, z, 0.9 * quick_u, 0.8 * quick_v)
    return z, np.interp(tau, frames, u), np.interp(tau, frames, v)


def _ring(w: float, h: float, c: float) -> tuple[float, float]:
    return w + 2 * c, h + 2 * c


def _ring_coord(u: float, v: float, edge: str, w: float, h: float, c: float) -> float:
    """Perimeter coordinate, clockwise from the top-left corner, of a point on the rectangle [−c, W+c]×[−c, H+c]."""
    rw, rh = _ring(w, h, c)
    if edge == "top":
        return u + c
    if edge == "right":
        return rw + v + c
    if edge == "bottom":
        return rw + rh + (w + c - u)
    return 2 * rw + rh + (h + c - v)


def _ring_point(s: float, w: float, h: float, c: float) -> tuple[float, float]:
    rw, rh = _ring(w, h, c)
    s %= 2 * (rw + rh)
    if s < rw:
        return s - c, -c
    if s < rw + rh:
        return w + c, s - rw - c
    if s < 2 * rw + rh:
        return w + c - (s - rw - rh), h + c
    return -c, h + c - (s - 2 * rw - rh)


def _outside(u: float, v: float, edge: str, c: float, w: float, h: float) -> tuple[float, float]:
    """Where a target at (u, v) ends up just beyond ``edge``."""
    return {"left": (-c, v), "right": (w + c, v), "top": (u, -c), "bottom": (u, h + c)}[edge]


def _apply_exit(ctx: SceneContext, e: ExitDraw, slot: tuple[int, int], u: FloatArray, v: FloatArray,
                clear: FloatArray) -> tuple[FloatArray, FloatArray, tuple[int, int]]:
    """Take the target out through ``e.edge`` and back in through ``e.reentry_edge``: it eases from its wander to
    just beyond the edge, travels round the outside of the image (a rectangle ``clear`` px beyond it, the short
    way) and eases back onto its wander, which has moved on meanwhile. Returns the path and (start, end) frame."""
    n, w, h = ctx.n, float(ctx.cam.width), float(ctx.cam.height)
    a, b = slot
    c = float(np.max(clear[a:b]))
    dist = max(max(abs(p - q) for p, q in zip(_outside(u[i], v[i], e.edge, c, w, h), (u[i], v[i]), strict=True))
               for i in range(a, b))
    ramp, hold = _fit(b - a, dist, e.speed_px, max(int(round(e.hold_frac * n)), 2))
    t0 = a + int(round(e.where * max(b - a - (2 * ramp + hold), 0)))
    t1, t2, t3 = t0 + ramp, t0 + ramp + hold, t0 + 2 * ramp + hold
    s0 = _ring_coord(*_outside(u[t1], v[t1], e.edge, c, w, h), e.edge, w, h, c)
    s1 = _ring_coord(*_outside(u[t2], v[t2], e.reentry_edge, c, w, h), e.reentry_edge, w, h, c)
    per = 2 * sum(_ring(w, h, c))
    ds = (s1 - s0 + per / 2) % per - per / 2  # the short way round
    out_u, out_v = u.copy(), v.copy()
    for i in range(t0, min(t3, n)):
        if i < t1:  # out: ease from the wander to beyond the edge
            k = float(smoothstep(np.array((i - t0) / ramp)))
            ou, ov = _outside(u[i], v[i], e.edge, c, w, h)
        elif i < t2:  # outside: round the ring
            k, (ou, ov) = 1.0, _ring_point(s0 + ds * float(smoothstep(np.array((i - t1) / hold))), w, h, c)
        else:  # back: ease from beyond the re-entry edge onto the wander
            k = 1.0 - float(smoothstep(np.array((i - t2) / ramp)))
            ou, ov = _outside(u[i], v[i], e.reentry_edge, c, w, h)
        out_u[i], out_v[i] = u[i] + k * (ou - u[i]), v[i] + k * (ov - v[i])
    return out_u, out_v, (t0, t3 - 1)


def _board(ctx: SceneContext, k: int, o: OcclusionDraw, slot: tuple[int, int], target: PlaneTrack,
           z: FloatArray, exclude: frozenset[str]) -> tuple[PlaneTrack, tuple[int, int], float, float]:
    """Occluder k: a fronto-parallel board that follows the target's path, displaced along the axis of
    ``o.side``. Full: it sweeps across (−1 → 0 → +1: in, over the target for the hold, out the far side),
    covering the target's extent over the slot plus a margin. Partial: it comes in until it covers ``o.cover`` of
    the target's extent along the axis, then withdraws. Outside its event it rests beyond the image.
    Returns the board, its (first, last) frame, its realised peak speed and its distance in front."""
    n, cam = ctx.n, ctx.cam
    a, b = slot
    uc, vc = _target_centre_px(ctx, target)
    # A full board follows the target loosely (it covers the target's extent around the smoothed path plus a
    # margin); a partial one, covering a fraction, follows it exactly, like a hand held over part of it.
    sigma = 8.0 if o.kind == "full" else 0.0
    su, sv = smooth(uc, sigma), smooth(vc, sigma)
    hw, hh = _box_extent([target.view(cam, i) for i in range(a, b)], su[a:b], sv[a:b])
    ex, ey = _SIDE[o.side]
    horizontal = ex != 0
    t_axis, t_perp = (hw, hh) if horizontal else (hh, hw)
    if o.kind == "full":
        b_axis = (t_axis + _COVER_MARGIN_PX) * o.size
    else:
        b_axis = t_axis * o.size
    b_perp = (t_perp + _COVER_MARGIN_PX) * (o.size if o.kind == "full" else 1.2)
    # Offset (along the side's direction) that puts the board beyond the image on that side, and for a sweep
    # beyond the opposite one, wherever the target is in the slot.
    pos, extent = (su, cam.width) if horizontal else (sv, cam.height)
    sign = ex if horizontal else ey
    own = pos[a:b] if sign < 0 else extent - pos[a:b]
    far = float(np.max(own)) + b_axis + _OUTSIDE_MARGIN_PX
    if o.kind == "full":
        far = max(far, float(np.max(extent - own)) + b_axis + _OUTSIDE_MARGIN_PX)
    hold = max(int(round(o.hold_frac * n)), 2)
    ramp, hold = _fit(b - a, far, o.speed_px, hold)
    t0 = a + int(round(o.where * max(b - a - (2 * ramp + hold), 0)))
    if o.kind == "full":
        off = -far * sweep(n, t0, ramp, hold)
    else:
        near = b_axis + t_axis - o.cover * 2 * t_axis
        off = far - (far - near) * pulse(n, t0, ramp, hold)
    t_end = t0 + 2 * ramp + hold
    held = np.clip(np.arange(n), t0, t_end)
    u, v = su[held] + ex * off, sv[held] + ey * off
    z_o = max(float(np.min(z[t0:t_end + 1])) - o.distance_m, 0.3)
    bw, bh = (2 * b_axis, 2 * b_perp) if horizontal else (2 * b_perp, 2 * b_axis)
    texture, _ = ctx.textures.crop(ctx.tex_rng, bw / bh, (0.3, 0.8), min_grey_sd=15.0, exclude=exclude)
    board = _track_from_image_path(ctx, LABEL_FIRST_OCCLUDER + k, (bw * z_o / cam.fx, bh * z_o / cam.fy), u, v,
                                   np.full(n, z_o), np.tile(np.eye(3), (n, 1, 1)), texture)
    return board, (t0, min(t_end, n - 1)), 1.5 * far / ramp, float(np.min(z[t0:t_end + 1])) - z_o


def _distractor(ctx: SceneContext, label: int, kind: str, target: PlaneTrack, z_t: FloatArray, z_back: float,
                exclude: frozenset[str]) -> PlaneTrack:
    """A second object wandering in view behind the target: 'colour' carries the target's texture rotated 180°
    (the same colour histogram) 0.2–0.6 m farther back; 'depth' another texture 4–12 cm behind the target."""
    rng, cam = ctx.rng, ctx.cam
    behind = rng.uniform(0.2, 0.6) if kind == "colour" else rng.uniform(0.04, 0.12)
    z = np.minimum(z_t + behind, z_back - 0.3)
    scale = rng.uniform(0.8, 1.25)
    size = (target.size_m[0] * scale, target.size_m[1] * scale)
    amp, length = rng.uniform(0.6, 0.9), rng.uniform(30, 60)
    gu, gv = amp * ctx.sn(length), amp * ctx.sn(length)
    angles = _angles(ctx, 8.0, 20.0, 15.0, 50)
    if kind == "colour":
        tex = target.texture
        texture = Texture.from_image(np.ascontiguousarray(tex.levels[0][::-1, ::-1]), tex.source + " rotated 180°")
    else:
        texture, _ = ctx.textures.crop(ctx.tex_rng, size[0] / size[1], (0.3, 0.6), min_grey_sd=28.0,
                                       exclude=exclude)
    u, v = _in_view(cam, size, z, gu, gv)
    return _track_from_image_path(ctx, label, size, u, v, z, rotations(angles), texture)


def _gain(ctx: SceneContext, d: RandomDraw) -> tuple[FloatArray, tuple[int, int] | None]:
    n, rng = ctx.n, ctx.rng
    slow = np.tanh(ctx.sn(150.0))
    at, sign = rng.uniform(0.2, 0.8), (1.0 if rng.random() < 0.5 else -1.0)
    if d.light == "abrupt":
        t = int(round(at * n))
        return 1.0 + sign * d.light_amplitude * smoothstep((np.arange(n) - t) / 2.0), (t, t + 2)
    return 1.0 + d.light_amplitude * slow, None


def _shake(ctx: SceneContext, d: RandomDraw) -> FloatArray | None:
    """(n, 3, 3) camera rotation jitter, or None. A pure rotation moves every depth's image by the same
    homography, so it cannot uncover a target an occluder hides."""
    length = ctx.rng.uniform(1.0, 2.5)
    noise = [ctx.sn(length) for _ in range(3)]
    if d.shake_deg == 0:
        return None
    a = math.radians(d.shake_deg)
    # tanh bounds the jitter: |image shift| ≤ f·tan(a) (7 px at 0.8°).
    return np.stack([rotation(0.3 * a * r, a * y, a * p) for r, y, p in zip(*np.tanh(noise), strict=True)])


def _shaken(track: PlaneTrack, rot: FloatArray | None) -> PlaneTrack:
    if rot is None:
        return track
    return dataclasses.replace(track, centre_m=np.einsum("nij,nj->ni", rot, track.centre_m), rot=rot @ track.rot)


def _covering_background(ctx: SceneContext, bg: PlaneTrack, rot: FloatArray | None) -> PlaneTrack:
    """The background, shaken and grown until it covers the view in every frame."""
    full = (0, 0, ctx.cam.width, ctx.cam.height)
    while True:
        shaken = _shaken(bg, rot)
        if all(rasterise(shaken.view(ctx.cam, i), full)[0].all() for i in range(ctx.n if rot is not None else 1)):
            return shaken
        bg = dataclasses.replace(bg, size_m=(bg.size_m[0] * 1.1, bg.size_m[1] * 1.1))


@dataclass(frozen=True)
class RandomPlan:
    """The draw and what building the scene made of it (frames of each event, realised speeds and distances)."""

    draw: RandomDraw
    occlusion_frames: tuple[tuple[int, int], ...]
    occlusion_speed_px: tuple[float, ...]
    occlusion_distance_m: tuple[float, ...]
    exit_frames: tuple[int, int] | None
    light_change_frames: tuple[int, int] | None
    distractors: tuple[tuple[str, int], ...]  # (kind, label) of each distractor kept


def _random(ctx: SceneContext) -> Scene:
    n, cam = ctx.n, ctx.cam
    d = draw_scene(ctx.rng, cam.fx)
    w_m = d.size_px * d.depth_m / cam.fx / max(1.0, d.aspect_hw)
    size = (w_m, w_m * d.aspect_hw)
    z, u, v = _motion(ctx, d, size)
    bg, bg_seq = _background(ctx, (min(float(np.max(z)) + 0.9, 4.2), 4.4), 8.0, 5.0)
    events: list[tuple[str, int]] = [("occlusion", k) for k in range(len(d.occlusions))]
    if d.exit is not None:
        events.append(("exit", 0))
    order = ctx.rng.permutation(MAX_OCCLUSIONS + 1)
    events = [events[i] for i in order if i < len(events)]
    slots = dict(zip(events, _slots(n, len(events)), strict=True))
    exit_frames = None
    if d.exit is not None:
        clear = _half_diag_px(cam, size, z) + _OUTSIDE_MARGIN_PX
        u, v, exit_frames = _apply_exit(ctx, d.exit, slots[("exit", 0)], u, v, clear)
    angles = _angles(ctx, ctx.rng.uniform(3, 15), ctx.rng.uniform(5, 30), ctx.rng.uniform(5, 20),
                     ctx.rng.uniform(30, 60))
    target, t_seq = _target(ctx, size, u, v, z, angles, frozenset({bg_seq}))
    holder = _holder(ctx, target, frozenset({t_seq}))
    boards, frames, speeds, dists = [], [], [], []
    for k, o in enumerate(d.occlusions):
        board, fr, speed, dist = _board(ctx, k, o, slots[("occlusion", k)], target, z, frozenset({t_seq}))
        boards.append(board)
        frames.append(fr)
        speeds.append(speed)
        dists.append(dist)
    z_back = float(bg.centre_m[0, 2])
    kept = []
    for kind in ("colour", "depth"):
        label = LABEL_FIRST_OCCLUDER + len(boards)
        dis = _distractor(ctx, label, kind, target, z, z_back, frozenset({t_seq}))
        if kind in d.distractors:
            boards.append(dis)
            kept.append((kind, label))
    gain, light_frames = _gain(ctx, d)
    rot = _shake(ctx, d)
    plan = RandomPlan(d, tuple(frames), tuple(speeds), tuple(dists), exit_frames, light_frames, tuple(kept))
    scene_events = {f"occlusion {k + 1} ({o.kind}, from the {o.side})": fr
                    for k, (o, fr) in enumerate(zip(d.occlusions, frames, strict=True))}
    if exit_frames is not None and d.exit is not None:
        scene_events[f"exit ({d.exit.edge} → {d.exit.reentry_edge})"] = exit_frames
    if light_frames is not None:
        scene_events["light change"] = light_frames
    return Scene(_covering_background(ctx, bg, rot), _shaken(target, rot), _shaken(holder, rot),
                 tuple(_shaken(b, rot) for b in boards), gain, scene_events, draw=plan)


# ---------------------------------------------------------------- the sequence


def _ranges(frames: Iterable[int]) -> list[list[int]]:
    """Sorted frame numbers as inclusive [first, last] runs."""
    out: list[list[int]] = []
    for f in sorted(frames):
        if out and f == out[-1][1] + 1:
            out[-1][1] = f
        else:
            out.append([f, f])
    return out


class RandomSequence(SyntheticSequence):
    """A scene of the ``random`` family: the fixed scenarios' sequence plus a moving camera (camera shake: the
    background is drawn per frame) and a choice of depth sensor (the ToF model replaces Kinect v1's depth)."""

    def __init__(self, scenario: str, seed: int = 0, frames: int | None = None, *,
                 kinect: KinectParams | None = None, texture_dir: Path | None = None) -> None:
        super().__init__(scenario, seed, frames, kinect=kinect, texture_dir=texture_dir)
        plan = self.scene.draw
        assert isinstance(plan, RandomPlan)
        self.plan: RandomPlan = plan
        self.draw: RandomDraw = plan.draw
        self.tof = ToFParams()
        if self.draw.depth_model == TOF:
            # The structured-light effects off (the base renderer's depth is replaced by the ToF model's) and a
            # white noise bank (ToF noise is independent per pixel).
            self.kinect = dataclasses.replace(self.kinect, projector_offset_m=0.0, edge_hole_probability=0.0,
                                              inv_depth_step_per_m=0.0, disparity_noise_units=0.0,
                                              noise_correlation_px=0.0)
        self.timeline: dict[str, Any] = self._timeline()
        self.factors: dict[str, str] = self._factors()

    @property
    def source(self) -> dict[str, Any]:
        src = super().source
        src["depth_model"] = self.draw.depth_model
        if self.draw.depth_model == TOF:
            src["tof"] = to_dict(self.tof)
        src["draw"] = dataclasses.asdict(self.draw)
        src["split"] = split_of(self.seed)
        return src

    def _render(self, i: int, bank: npt.NDArray[np.float32], colour_bank: npt.NDArray[np.uint8],
                background: tuple[npt.NDArray[np.uint8], npt.NDArray[np.float32]]) -> RenderedFrame:
        if self.draw.shake_deg > 0:
            background = self._render_background(i)
        out = super()._render(i, bank, colour_bank, background)
        if self.draw.depth_model != TOF:
            return out
        rng = self._rng(_STREAM_TOF, i)
        return dataclasses.replace(out, depth_m=measure_tof_depth(out.inv_depth, bank_slice(bank, rng), rng, self.tof))

    # ------------------------------------------------------------ what happened where

    def _hidden_by(self, layer: PlaneTrack, i: int) -> tuple[int, int]:
        """(target outline pixels that ``layer`` is in front of, outline pixels) in frame i."""
        view = self.target_view(i)
        roi = view.pixel_roi(WIDTH, HEIGHT)
        lv = layer.view(self.cam, i)
        lroi = lv.pixel_roi(WIDTH, HEIGHT)
        if roi is None or lroi is None:
            return 0, 0 if roi is None else self.visibility[i].outline_px
        if lroi[0] >= roi[2] or lroi[2] <= roi[0] or lroi[1] >= roi[3] or lroi[3] <= roi[1]:
            return 0, self.visibility[i].outline_px
        inside, iz = rasterise(view, roi)
        l_inside, l_iz = rasterise(lv, roi)
        return int((inside & l_inside & (l_iz > iz)).sum()), int(inside.sum())

    def _centre_px(self, track: PlaneTrack) -> FloatArray:
        c = track.centre_m
        return np.stack([c[:, 0] * self.cam.fx / c[:, 2] + self.cam.cx, c[:, 1] * self.cam.fy / c[:, 2] + self.cam.cy],
                        axis=1)

    def _timeline(self) -> dict[str, Any]:
        n, plan = len(self), self.plan
        absent = [i for i, g in enumerate(self.ground_truth) if g.state is GTState.ABSENT]
        outside = [i for i, v in enumerate(self.visibility) if v.outline_px == 0]
        hidden = [i for i, v in enumerate(self.visibility) if v.outline_px > 0 and v.visible_px == 0]
        occ = []
        for k, o in enumerate(self.draw.occlusions):
            board = self.scene.occluders[k]
            covering, fractions = [], []
            first, last = plan.occlusion_frames[k]
            for i in range(first, last + 1):  # outside its event the board rests beyond the image
                px, total = self._hidden_by(board, i)
                if px:
                    covering.append(i)
                    fractions.append(px / total)
            occ.append({
                "board": k + 1, "label": board.label, "kind": o.kind, "from": o.side,
                "frames": list(plan.occlusion_frames[k]),
                "covering_frames": _ranges(covering),
                "target_hidden_frames": _ranges(sorted(set(covering) & set(hidden))),
                "max_covered_fraction": round(max(fractions), 4) if fractions else 0.0,
                "peak_speed_px_per_frame": round(plan.occlusion_speed_px[k], 2),
                "distance_in_front_m": round(plan.occlusion_distance_m[k], 3),
            })
        out: dict[str, Any] = {
            "absent_frames": _ranges(absent), "outside_frames": _ranges(outside), "hidden_frames": _ranges(hidden),
            "occlusions": occ,
        }
        if self.draw.exit is not None and plan.exit_frames is not None:
            a, b = plan.exit_frames
            gone = [i for i in outside if a <= i <= b]
            out["exit"] = {"edge": self.draw.exit.edge, "reentry_edge": self.draw.exit.reentry_edge,
                           "frames": [a, b], "outside_frames": _ranges(gone)}
        tc = self._centre_px(self.scene.target)
        diag = np.array([float(np.hypot(*np.ptp(self.target_view(i).corners_px, axis=0))) for i in range(n)])
        dis = []
        for kind, label in plan.distractors:
            track = next(t for t in self.scene.occluders if t.label == label)
            dc = self._centre_px(track)
            reach = 0.5 * diag + 0.5 * np.hypot(*track.size_m) * self.cam.fx / track.centre_m[:, 2] + 20.0
            near = np.flatnonzero(np.hypot(*(dc - tc).T) < reach)
            dis.append({"kind": kind, "label": label, "present_frames": [[0, n - 1]],
                        "near_target_frames": _ranges(int(i) for i in near)})
        out["distractors"] = dis
        if plan.light_change_frames is not None:
            out["light_change_frames"] = list(plan.light_change_frames)
        visible = np.array([v.visible_px > 0 for v in self.visibility])
        both = visible[1:] & visible[:-1]
        speed = np.hypot(*np.diff(tc, axis=0).T)[both]
        out["speed_p95_px_per_frame"] = round(float(np.percentile(speed, 95)), 3) if speed.size else 0.0
        return out

    def _factors(self) -> dict[str, str]:
        d = self.draw
        bands = {f.name: f.bands for f in FACTORS}
        return {
            "motion": d.motion,
            "speed": _band(self.timeline["speed_p95_px_per_frame"], SPEED_BANDS_PX, bands["speed"]),
            "size": _band(d.size_px, SIZE_BANDS_PX, bands["size"]),
            "occlusions": str(len(d.occlusions)),
            "exit": "yes" if d.exit is not None else "no",
            "distractor": {(): "none", ("colour",): "colour", ("depth",): "depth"}.get(d.distractors, "both"),
            "light": d.light,
            "shake": "yes" if d.shake_deg > 0 else "no",
            "depth model": d.depth_model,
        }

    def scene_record(self) -> dict[str, Any]:
        """What ``scene.json`` holds: the draw, the factor bands, and on which frames what happens."""
        return {"format": SCENE_FORMAT, "version": SCENE_VERSION, "scenario": NAME, "seed": self.seed,
                "split": split_of(self.seed), "frames": len(self), "draw": dataclasses.asdict(self.draw),
                "factors": self.factors, "timeline": self.timeline}


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def scene_json(seq: RandomSequence) -> str:
    return json.dumps(seq.scene_record(), indent=1, sort_keys=True, ensure_ascii=False, default=_json_default) + "\n"


def write_random_scene(out_dir: Path | str, seed: int, frames: int | None = None, *, overwrite: bool = False,
                       progress: Callable[[Iterator[Frame], int], Iterable[Frame]] | None = None,
                       texture_dir: Path | None = None) -> Path:
    """Write scene ``seed`` as :func:`~sessions.synthetic.sequence.write_scenario` writes a scenario, plus
    ``scene.json`` beside it (from the same built scene).

    Args:
        texture_dir: as for :func:`~sessions.synthetic.sequence.make_scenario`.
    """
    seq = make_scenario(NAME, seed, frames, texture_dir=texture_dir)
    assert isinstance(seq, RandomSequence)
    stream: Iterable[Frame] = seq.frames() if progress is None else progress(seq.frames(), len(seq))
    path = Path(write_sequence(out_dir, seq.name, seq.fps, stream, seq.flags, seq.source, overwrite=overwrite))
    (path / "scene.json").write_text(scene_json(seq), encoding="utf-8")
    return path


FAMILIES[NAME] = ScenarioSpec(NAME, "randomised scene family: the seed draws motion, occlusions, exits, distractors, "
                              "lighting, shake and the depth sensor", DEFAULT_FRAMES,
                              "everything at once, drawn per seed (ctrack synth random --list-factors)")
RECIPES[NAME] = _random
SEQUENCE_TYPES[NAME] = RandomSequence
