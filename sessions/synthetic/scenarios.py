"""The five scenarios: what each one scripts (target path, background, occluders, lighting).

Each recipe turns a seeded generator into a :class:`Scene`: per-frame 3-D poses of a textured target,
a textured background plane and textured occluder planes. Event times are fractions of the sequence
length (with floors in frames) so a short test sequence still contains its challenge; motion time
scales are in frames (physical time at 30 fps), so short sequences do not move faster.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from sessions.synthetic.geometry import Intrinsics, PlaneView, rasterise, rotation, rotations, view_plane
from sessions.synthetic.motion import pulse, scale_for_speed, smooth, smooth_noise, sweep
from sessions.synthetic.textures import Texture, Textures

if TYPE_CHECKING:  # sequence.py imports this module
    from sessions.synthetic.sequence import SyntheticSequence

FloatArray = npt.NDArray[np.float64]

LABEL_BACKGROUND = 0
LABEL_TARGET = 1
#: The hand and forearm holding the target.
LABEL_HOLDER = 2
#: Occluder k (0-based) has label LABEL_FIRST_OCCLUDER + k.
LABEL_FIRST_OCCLUDER = 3
# Gap kept between the image border and the target's half-diagonal while it wanders freely, px.
_VIEW_MARGIN_PX = 8.0
# Extra clearance around the target when an occluder must hide it completely, px.
_COVER_MARGIN_PX = 6.0


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    description: str
    default_frames: int
    challenge: str


@dataclass(frozen=True)
class PlaneTrack:
    """A textured rectangle and its pose in every frame."""

    label: int
    size_m: tuple[float, float]
    centre_m: FloatArray  # (n, 3) camera frame
    rot: FloatArray  # (n, 3, 3)
    texture: Texture
    # A near-uniform surface is painted in this one BGR colour instead of warping its texture (cheaper,
    # and motion blur, invisible on it, is skipped).
    flat_bgr: tuple[int, int, int] | None = None

    def view(self, cam: Intrinsics, i: int) -> PlaneView:
        return view_plane(cam, self.centre_m[i], self.rot[i], self.size_m)


@dataclass(frozen=True)
class Scene:
    background: PlaneTrack
    target: PlaneTrack
    holder: PlaneTrack
    occluders: tuple[PlaneTrack, ...]
    gain: FloatArray  # (n,) global colour gain (lighting)
    events: dict[str, tuple[int, int]]  # scripted stretches, "occlusion 1" → (first, last) frame
    # What a scene family's seed drew (``random``: a RandomDraw); None for the five fixed scenarios.
    draw: object = None


@dataclass
class SceneContext:
    """What a recipe draws from: length, camera, its random streams, the texture source."""

    n: int
    cam: Intrinsics
    rng: np.random.Generator  # motion, timings, sizes
    tex_rng: np.random.Generator  # texture choice (a separate stream: textures differ by seed independently)
    textures: Textures
    # Random processes are drawn this long and cut to n, so the draws — and so the start of the
    # sequence, where trackers are initialised — do not depend on the requested length.
    n_draw: int

    def sn(self, length: float) -> FloatArray:
        return smooth_noise(self.rng, max(self.n, self.n_draw), length)[: self.n]


# ---------------------------------------------------------------- building blocks


def _half_diag_px(cam: Intrinsics, size_m: tuple[float, float], z: FloatArray) -> FloatArray:
    """Half the projected diagonal: a bound on the target's extent from its centre at any roll."""
    return 0.5 * math.hypot(*size_m) * cam.fx / z


def _in_view(cam: Intrinsics, size_m: tuple[float, float], z: FloatArray, gu: FloatArray, gv: FloatArray
             ) -> tuple[FloatArray, FloatArray]:
    """Map unbounded smooth processes to an image-space centre path that keeps the whole target in view:
    centre ± span·tanh(g), span = half the image minus the target's half-diagonal and a margin."""
    hd = _half_diag_px(cam, size_m, z)
    span_u = np.maximum(cam.width / 2 - hd - _VIEW_MARGIN_PX, 0.0)
    span_v = np.maximum(cam.height / 2 - hd - _VIEW_MARGIN_PX, 0.0)
    return cam.width / 2 + span_u * np.tanh(gu), cam.height / 2 + span_v * np.tanh(gv)


def _wander(ctx: SceneContext, z: FloatArray, size_m: tuple[float, float], length: float, amp_u: float,
            amp_v: float) -> tuple[FloatArray, FloatArray]:
    """A random in-view path with time scale ``length`` frames."""
    return _in_view(ctx.cam, size_m, z, amp_u * ctx.sn(length), amp_v * ctx.sn(length))


def _angles(ctx: SceneContext, roll_deg: float, yaw_deg: float, pitch_deg: float, length: float) -> FloatArray:
    """Smoothly varying orientation, bounded by the amplitudes (tanh of unit-variance processes)."""
    amps = np.radians([roll_deg, yaw_deg, pitch_deg])
    return np.stack([a * np.tanh(ctx.sn(length)) for a in amps], axis=1)


def _track_from_image_path(ctx: SceneContext, label: int, size_m: tuple[float, float], u: FloatArray, v: FloatArray,
                           z: FloatArray, rot: FloatArray, texture: Texture) -> PlaneTrack:
    """Back-project an image-space centre path at depth z to 3-D: X = (u − c_x)·z / f_x."""
    cam = ctx.cam
    centre = np.stack([(u - cam.cx) * z / cam.fx, (v - cam.cy) * z / cam.fy, z], axis=1)
    return PlaneTrack(label, size_m, centre, rot, texture)


def _target(ctx: SceneContext, size_m: tuple[float, float], u: FloatArray, v: FloatArray, z: FloatArray,
            angles: FloatArray, exclude: frozenset[str]) -> tuple[PlaneTrack, str]:
    texture, seq = ctx.textures.crop(ctx.tex_rng, size_m[0] / size_m[1], (0.3, 0.6), min_grey_sd=28.0,
                                     exclude=exclude)
    return _track_from_image_path(ctx, LABEL_TARGET, size_m, u, v, z, rotations(angles), texture), seq


def _background(ctx: SceneContext, z_range: tuple[float, float], max_yaw_deg: float, max_pitch_deg: float
                ) -> tuple[PlaneTrack, str]:
    """A static, slightly slanted plane that covers the whole view."""
    cam = ctx.cam
    zb = ctx.rng.uniform(*z_range)
    rot = rotation(0.0, math.radians(ctx.rng.uniform(-max_yaw_deg, max_yaw_deg)),
                   math.radians(ctx.rng.uniform(-max_pitch_deg, max_pitch_deg)))
    centre = np.array([0.0, 0.0, zb])
    w = 1.3 * zb * cam.width / cam.fx
    full = (0, 0, cam.width, cam.height)
    while True:  # a slanted plane needs a little more than the frustum; grow until every pixel is covered
        size = (w, w * cam.height / cam.width)
        inside, _ = rasterise(view_plane(cam, centre, rot, size), full)
        if inside.all():
            break
        w *= 1.2
    texture, seq = ctx.textures.crop(ctx.tex_rng, cam.width / cam.height, (0.65, 1.0), min_grey_sd=25.0)
    n = ctx.n
    return PlaneTrack(LABEL_BACKGROUND, size, np.tile(centre, (n, 1)), np.tile(rot, (n, 1, 1)), texture), seq


def _box_extent(views: list[PlaneView], u_ref: FloatArray, v_ref: FloatArray) -> tuple[float, float]:
    """Largest horizontal and vertical distance from (u_ref, v_ref) to the target's outline over frames."""
    hw = hh = 0.0
    for view, u0, v0 in zip(views, u_ref, v_ref, strict=True):
        x0, y0, x1, y1 = view.bbox()
        hw = max(hw, x1 - u0, u0 - x0)
        hh = max(hh, y1 - v0, v0 - y0)
    return hw, hh


def _holder(ctx: SceneContext, target: PlaneTrack, exclude: frozenset[str]) -> PlaneTrack:
    """The hand and forearm holding the target: a strip from just behind the target's lower half down
    and back towards the (unseen) body. In depth it is a surface touching the target at nearly the same
    distance, as on real hand-held-object Kinect data, so depth segmentation cannot simply take the
    nearest blob."""
    n = ctx.n
    length_m, width_m = 0.9, ctx.rng.uniform(0.07, 0.09)
    side = ctx.rng.choice([-1.0, 1.0])
    lean = np.radians(side * ctx.rng.uniform(10.0, 35.0) + 12.0 * np.tanh(ctx.sn(60)))
    t, r = target.centre_m, target.rot
    h_t = target.size_m[1]
    # Grip point: on the target's vertical axis, 35% of its height below the centre, 4 cm behind it.
    grip = t + 0.35 * h_t * r[:, :, 1] + 0.04 * r[:, :, 2]
    # Forearm direction: down (image +y), leaning sideways, and away from the camera towards the body.
    d = np.stack([np.sin(lean), np.cos(lean), np.full(n, 0.35)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    across = np.cross(np.array([0.0, 0.0, 1.0]), d)
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    normal = np.cross(d, across)
    rot = np.stack([d, across, normal], axis=2)  # columns: along the arm, across it, its normal
    centre = grip + 0.5 * length_m * d
    crop, _ = ctx.textures.crop(ctx.tex_rng, length_m / width_m, (0.1, 0.2), min_grey_sd=8.0, exclude=exclude)
    # A sleeve or skin is nearly uniform: the crop's mean colour (sensor noise and blur add the rest).
    b, g, r_ = (int(round(c)) for c in crop.levels[0].reshape(-1, 3).mean(axis=0))
    return PlaneTrack(LABEL_HOLDER, (length_m, width_m), centre, rot, crop, flat_bgr=(b, g, r_))


def _occluder(ctx: SceneContext, k: int, target: PlaneTrack, offset_px: Callable[[float], FloatArray],
              width_px: float, height_px: float, z_o: float, exclude: frozenset[str]) -> PlaneTrack:
    """A fronto-parallel board at depth ``z_o`` that follows the target's smoothed path, displaced
    horizontally by ``offset_px(width_px)`` (|offset| ≥ W + width/2 puts it out of view)."""
    cam = ctx.cam
    u_t, v_t = _target_centre_px(ctx, target)
    u = smooth(u_t, 8.0) + offset_px(width_px)
    v = smooth(v_t, 8.0)
    size_m = (width_px * z_o / cam.fx, height_px * z_o / cam.fy)
    texture, _ = ctx.textures.crop(ctx.tex_rng, width_px / height_px, (0.3, 0.8), min_grey_sd=15.0, exclude=exclude)
    z = np.full(ctx.n, z_o)
    return _track_from_image_path(ctx, LABEL_FIRST_OCCLUDER + k, size_m, u, v, z,
                                  np.tile(np.eye(3), (ctx.n, 1, 1)), texture)


def _target_centre_px(ctx: SceneContext, target: PlaneTrack) -> tuple[FloatArray, FloatArray]:
    tc = target.centre_m
    return tc[:, 0] * ctx.cam.fx / tc[:, 2] + ctx.cam.cx, tc[:, 1] * ctx.cam.fy / tc[:, 2] + ctx.cam.cy


def _gain(ctx: SceneContext, amplitude: float) -> FloatArray:
    """Slow lighting change (time scale 5 s)."""
    return 1.0 + amplitude * np.tanh(ctx.sn(150.0))


def _crossing(ctx: SceneContext, side: float, phase: FloatArray) -> Callable[[float], FloatArray]:
    """Board offset for a pass across the view: ``phase`` −1 → 0 → +1 (see :func:`sweep`)."""
    return lambda width_px: side * _far(ctx, width_px) * phase


def _intrusion(ctx: SceneContext, side: float, p: FloatArray, target_half_w: float, cover: float
               ) -> Callable[[float], FloatArray]:
    """Board offset for coming in from one side (``p`` 0 → 1), hiding ``cover`` of the target's width,
    and withdrawing the same way."""
    def offset(width_px: float) -> FloatArray:
        far = _far(ctx, width_px)
        # Centre distance at which the board's near edge reaches `cover` of the target's width.
        near = width_px / 2 + target_half_w - cover * 2 * target_half_w
        return side * (far - (far - near) * p)
    return offset


def _frames(n: int, frac: float, floor: int) -> int:
    return max(floor, int(round(frac * n)))


def _far(ctx: SceneContext, width_px: float) -> float:
    """An offset that puts a board of this width fully outside the image wherever the target is."""
    return ctx.cam.width + width_px / 2 + 10.0


# ---------------------------------------------------------------- recipes


def _note(ctx: SceneContext) -> Scene:
    n, rng, cam = ctx.n, ctx.rng, ctx.cam
    bg, bg_seq = _background(ctx, (2.6, 3.8), 15.0, 8.0)
    z = rng.uniform(1.3, 1.7) + 0.08 * np.tanh(ctx.sn(120))
    w = rng.uniform(0.14, 0.17)
    size = (w, w * rng.uniform(1.3, 1.45))
    # Full occlusion: the board enters, hides the target for `hold` frames, leaves on the far side. Its
    # ramps are walking-pace (peak ~15–20 px/frame), so a tracker that learnt the board can follow it.
    ramp, hold = _frames(n, 0.1, 3), _frames(n, rng.uniform(0.04, 0.07), 4)
    t_occ = int(round(rng.uniform(0.3, 0.45) * n))
    occ_end = t_occ + 2 * ramp + hold
    # Fast bursts away from the occlusion (so "fast" and "hidden" are separate challenges).
    env = np.zeros(n)
    b_ramp, b_hold = _frames(n, 0.03, 2), _frames(n, 0.08, 3)
    for lo, hi in ((int(0.12 * n), t_occ - int(0.05 * n)), (occ_end + int(0.05 * n), int(0.95 * n))):
        room = hi - lo - (2 * b_ramp + b_hold)
        where = rng.uniform()  # drawn even when unused, so later draws do not depend on the length
        if room >= 0:
            env += pulse(n, lo + where * room, b_ramp, b_hold)
    base_u, base_v = 0.75 * ctx.sn(40), 0.6 * ctx.sn(40)
    fast_u, fast_v = ctx.sn(6), 0.7 * ctx.sn(6)

    def path(s: float) -> tuple[FloatArray, FloatArray]:
        return _in_view(cam, size, z, base_u + s * env * fast_u, base_v + s * env * fast_v)

    # The burst strength that makes the peak speed a seeded 18–24 px/frame.
    u, v = path(scale_for_speed(path, rng.uniform(18.0, 24.0)))
    target, t_seq = _target(ctx, size, u, v, z, _angles(ctx, 6.0, 15.0, 12.0, 60), frozenset({bg_seq}))
    # Board big enough to cover the target's outline throughout the hold, wherever it moves.
    window = (t_occ + ramp, t_occ + ramp + hold)
    frames = range(window[0], window[1] + 1)
    views = [target.view(cam, i) for i in frames]
    uc, vc = _target_centre_px(ctx, target)
    su, sv = smooth(uc, 8.0), smooth(vc, 8.0)
    hw, hh = _box_extent(views, su[window[0]:window[1] + 1], sv[window[0]:window[1] + 1])
    width_px, height_px = 2 * (hw + _COVER_MARGIN_PX), 2 * (hh + _COVER_MARGIN_PX)
    side = rng.choice([-1.0, 1.0])
    phase = sweep(n, t_occ, ramp, hold)
    z_o = max(float(z[t_occ]) - rng.uniform(0.35, 0.6), 0.6)
    occ = _occluder(ctx, 0, target, lambda wpx: side * _far(ctx, wpx) * phase, width_px, height_px, z_o,
                    frozenset({t_seq}))
    return Scene(bg, target, _holder(ctx, target, frozenset({t_seq})), (occ,), _gain(ctx, rng.uniform(0.0, 0.03)),
                 {"full occlusion": window})


def _book(ctx: SceneContext) -> Scene:
    rng = ctx.rng
    bg, bg_seq = _background(ctx, (2.6, 3.8), 15.0, 8.0)
    # Towards and away from the camera too: ±0.3 m at ~1.6 m is a ±20 % scale change.
    z = rng.uniform(1.5, 1.7) + 0.3 * np.tanh(ctx.sn(80))
    w = rng.uniform(0.16, 0.19)
    size = (w, w * rng.uniform(1.25, 1.4))
    # Waved about: quicker and more rotated than the gloves (pages turn towards and away from the camera).
    u, v = _wander(ctx, z, size, rng.uniform(22, 28), 0.85, 0.7)
    target, t_seq = _target(ctx, size, u, v, z, _angles(ctx, 15.0, 40.0, 25.0, 40), frozenset({bg_seq}))
    return Scene(bg, target, _holder(ctx, target, frozenset({t_seq})), (), _gain(ctx, rng.uniform(0.05, 0.1)), {})


def _glove_motion(ctx: SceneContext) -> tuple[FloatArray, tuple[float, float], FloatArray, FloatArray, FloatArray]:
    """Depth, size, image path and orientation of a hand-held glove (both glove scenarios)."""
    rng = ctx.rng
    z = rng.uniform(1.1, 1.5) + 0.1 * np.tanh(ctx.sn(100))
    w = rng.uniform(0.11, 0.14)
    size = (w, w * rng.uniform(1.4, 1.6))
    u, v = _wander(ctx, z, size, 30, 0.8, 0.65)
    return z, size, u, v, _angles(ctx, 12.0, 20.0, 15.0, 45)


def _glove1(ctx: SceneContext) -> Scene:
    n, rng, cam = ctx.n, ctx.rng, ctx.cam
    bg, bg_seq = _background(ctx, (2.6, 3.8), 15.0, 8.0)
    z, size, u, v, angles = _glove_motion(ctx)
    target, t_seq = _target(ctx, size, u, v, z, angles, frozenset({bg_seq}))
    uc, vc = _target_centre_px(ctx, target)
    su, sv = smooth(uc, 8.0), smooth(vc, 8.0)
    occluders = []
    events = {}
    # Pass 1: a narrow-to-medium board crosses in front (partial, sometimes briefly full occlusion).
    ramp1, hold1 = _frames(n, rng.uniform(0.06, 0.1), 3), _frames(n, rng.uniform(0.01, 0.03), 2)
    t1 = int(round(rng.uniform(0.15, 0.3) * n))
    win1 = (t1 + ramp1, t1 + ramp1 + hold1)
    # Pass 2: a board comes in from one side, covers a seeded fraction of the target's width, withdraws.
    ramp2, hold2 = _frames(n, 0.08, 3), _frames(n, rng.uniform(0.04, 0.08), 3)
    t2 = int(round(rng.uniform(0.55, 0.65) * n))
    win2 = (t2 + ramp2, t2 + ramp2 + hold2)
    for k, (t0, ramp, hold, win) in enumerate(((t1, ramp1, hold1, win1), (t2, ramp2, hold2, win2))):
        views = [target.view(cam, i) for i in range(win[0], win[1] + 1)]
        hw, hh = _box_extent(views, su[win[0]:win[1] + 1], sv[win[0]:win[1] + 1])
        height_px = 2 * (hh + _COVER_MARGIN_PX)
        side = rng.choice([-1.0, 1.0])
        z_o = max(float(z[t0]) - rng.uniform(0.3, 0.55), 0.6)
        if k == 0:
            width_px = 2 * hw * rng.uniform(0.6, 1.2)
            offset = _crossing(ctx, side, sweep(n, t0, ramp, hold))
        else:
            width_px = 2 * hw * rng.uniform(0.8, 1.5)
            # Covers a seeded fraction of the target's width during the hold.
            offset = _intrusion(ctx, side, pulse(n, t0, ramp, hold), hw, rng.uniform(0.4, 0.8))
        occluders.append(_occluder(ctx, k, target, offset, width_px, height_px, z_o, frozenset({t_seq})))
        events[f"occlusion {k + 1}"] = (t0, t0 + 2 * ramp + hold)
    return Scene(bg, target, _holder(ctx, target, frozenset({t_seq})), tuple(occluders),
                 _gain(ctx, rng.uniform(0.02, 0.05)), events)


def _glove2(ctx: SceneContext) -> Scene:
    n, rng, cam = ctx.n, ctx.rng, ctx.cam
    bg, bg_seq = _background(ctx, (2.6, 3.8), 15.0, 8.0)
    z, size, u, v, angles = _glove_motion(ctx)
    # Excursion: pulled out of one side, fully outside for `hold` frames, then back to its wander.
    hold = _frames(n, rng.uniform(0.08, 0.14), 4)
    side = rng.choice(["left", "right", "top"])
    start_frac = rng.uniform(0.3, 0.45)
    clear = _half_diag_px(cam, size, z) + 10.0
    # Distance that puts the whole target outside wherever it would have been (taken over the whole
    # path so the ramp can be sized before the excursion is placed).
    if side == "left":
        dist = float(np.max(u + clear))
    elif side == "right":
        dist = float(np.max(cam.width + clear - u))
    else:
        dist = float(np.max(v + clear))
    # A smoothstep ramp peaks at 1.5·dist/ramp: keep that at a hand's pace (≤ 18 px/frame) where the
    # length allows, and finish the return by 85 % of the sequence.
    ramp = int(np.clip(np.ceil(1.5 * dist / 18.0), _frames(n, 0.1, 3), _frames(n, 0.2, 3)))
    t_out = int(round(min(start_frac * n, 0.85 * n - 2 * ramp - hold)))
    p = pulse(n, t_out, ramp, hold)
    # The wander pauses while the glove is away (path time advances at 1 − p), so it comes back where
    # it left, as a hand putting it back does, and wanders on from there.
    tau = np.cumsum(1.0 - p) - (1.0 - p[0])
    frames = np.arange(n, dtype=np.float64)
    u, v = np.interp(tau, frames, u), np.interp(tau, frames, v)
    if side == "left":
        u = u - dist * p
    elif side == "right":
        u = u + dist * p
    else:
        v = v - dist * p
    target, t_seq = _target(ctx, size, u, v, z, angles, frozenset({bg_seq}))
    return Scene(bg, target, _holder(ctx, target, frozenset({t_seq})), (), _gain(ctx, rng.uniform(0.0, 0.04)),
                 {f"out of view ({side})": (t_out + ramp, t_out + ramp + hold)})


def _approach(ctx: SceneContext) -> Scene:
    n, rng = ctx.n, ctx.rng
    # Slant kept small: the target starts only ~0.4 m in front of the background.
    bg, bg_seq = _background(ctx, (3.85, 4.0), 4.0, 3.0)
    z0, z1 = rng.uniform(3.3, 3.45), rng.uniform(0.95, 1.1)
    t0, t1 = _frames(n, 0.1, 3), int(round(0.9 * n))
    # Progress along the approach: integral of a positive, randomly varying speed, zero before t0 and
    # after t1, with smooth starts and stops.
    speed = (1.0 + 0.5 * np.tanh(ctx.sn(30))) * pulse(n, t0, max((t1 - t0) / 6, 1.0), (t1 - t0) * 2 / 3)
    progress = np.cumsum(speed)
    progress /= progress[-1]
    z = z0 + (z1 - z0) * progress
    w = rng.uniform(0.18, 0.22)
    size = (w, w * rng.uniform(1.2, 1.35))
    u, v = _wander(ctx, z, size, 60, 0.35, 0.3)
    target, t_seq = _target(ctx, size, u, v, z, _angles(ctx, 4.0, 8.0, 6.0, 60), frozenset({bg_seq}))
    return Scene(bg, target, _holder(ctx, target, frozenset({t_seq})), (), _gain(ctx, rng.uniform(0.0, 0.03)),
                 {"approach": (t0, t1)})


SCENARIOS: dict[str, ScenarioSpec] = {
    "note": ScenarioSpec("note", "fast motion with a full occlusion (like the paper's Note)", 600,
                         "fast motion (peak 18–24 px/frame in bursts), one full occlusion by a board passing in front"),
    "book": ScenarioSpec("book", "random motion (like the paper's Book)", 600,
                         "quick random 3-D motion with strong in- and out-of-plane rotation, motion blur, "
                         "lighting change"),
    "glove1": ScenarioSpec("glove1", "random motion with occlusion (like the paper's Glove1)", 600,
                           "random motion; one board crosses in front, another covers part of the target and withdraws"),
    "glove2": ScenarioSpec("glove2", "random motion, leaves the field of view and comes back (like Glove2)", 400,
                           "random motion; the target leaves the view fully for a stretch, then returns"),
    "approach": ScenarioSpec("approach", "the target moves towards the camera (scale change)", 300,
                             "depth falls from ~3.4 m to ~1.0 m: the box grows ~3.3×, depth noise shrinks ~11×"),
}

#: Scene families: one name whose seed draws a whole scene (``random``, :mod:`sessions.synthetic.random_scene`,
#: which registers itself here, in RECIPES and in SEQUENCE_TYPES). Kept apart from SCENARIOS, the five fixed
#: scenarios that ``--scenarios all`` and the per-scenario tests run over.
FAMILIES: dict[str, ScenarioSpec] = {}

#: Scenarios whose sequence needs more than :class:`~sessions.synthetic.sequence.SyntheticSequence` (a moving
#: camera, another depth sensor): name → the subclass :func:`~sessions.synthetic.sequence.make_scenario` builds.
SEQUENCE_TYPES: dict[str, type[SyntheticSequence]] = {}


def scenario_spec(name: str) -> ScenarioSpec:
    """The spec of a fixed scenario or a scene family; the error lists both."""
    spec = SCENARIOS.get(name) or FAMILIES.get(name)
    if spec is None:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join([*SCENARIOS, *FAMILIES])}")
    return spec


RECIPES: dict[str, Callable[[SceneContext], Scene]] = {
    "note": _note, "book": _book, "glove1": _glove1, "glove2": _glove2, "approach": _approach,
}
