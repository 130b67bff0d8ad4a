"""Building a scene of the ``random`` family from its draw (:func:`build_scene`, the family's recipe): the
target's motion, its exit, the occluding boards, the distractors, the lighting and the camera shake as plane
tracks, and the frames each event takes (:class:`RandomPlan`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sessions.synthetic.geometry import rasterise, rotation, rotations
from sessions.synthetic.motion import pulse, scale_for_speed, smooth, smoothstep, sweep
from sessions.synthetic.random_draw import MAX_OCCLUSIONS, ExitDraw, OcclusionDraw, RandomDraw, draw_scene
from sessions.synthetic.scenarios import (
    LABEL_FIRST_OCCLUDER,
    PlaneTrack,
    Scene,
    SceneContext,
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
from sessions.synthetic.textures import Texture

FloatArray = npt.NDArray[np.float64]
# Clearance that puts the whole target (or a board) outside the image, beyond its half-diagonal, px. Covers the
# camera shake's image motion (≤ 7 px at 0.8°).
_OUTSIDE_MARGIN_PX = 16.0
_COVER_MARGIN_PX = 6.0
# Events live between these fractions of the sequence (the start is for initialising trackers).
_EVENTS_FROM, _EVENTS_TO = 0.12, 0.95
_MIN_RAMP = 4
# Image-space unit vector from the target towards the side a board comes from / the target leaves by.
_SIDE = {"left": (-1.0, 0.0), "right": (1.0, 0.0), "top": (0.0, -1.0), "bottom": (0.0, 1.0)}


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


def build_scene(ctx: SceneContext) -> Scene:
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
