"""What a seed of the ``random`` scene family draws (:func:`draw_scene`), the factors ``ctrack table`` breaks
results down by (:data:`FACTORS`) and the train/test split (:data:`TRAIN_SEEDS`, :data:`TEST_SEEDS`);
:mod:`sessions.synthetic.random_build` makes a scene of a draw, :mod:`sessions.synthetic.random_scene` renders it.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import numpy as np

from sessions.synthetic.kinect import KinectParams
from sessions.synthetic.sequence import _STREAM_MOTION

NAME = "random"
#: Scenes every default, threshold and rule may be tuned on.
TRAIN_SEEDS = range(0, 100)
#: Scenes results are reported on; never tuned on.
TEST_SEEDS = range(1000, 1100)
DEFAULT_FRAMES = 400
MOTIONS = ("smooth", "random", "fast", "stop-and-go", "towards-away")
EDGES = ("left", "right", "top", "bottom")
LIGHTS = ("none", "slow", "abrupt")
KINECT_V1, TOF = "kinect-v1", "tof"
MAX_OCCLUSIONS = 3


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


def band_of(value: float, edges: tuple[float, float], names: tuple[str, ...]) -> str:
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
