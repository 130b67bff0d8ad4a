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

The **split** is fixed in :mod:`sessions.synthetic.random_draw` and nowhere else: every default, threshold and
rule is chosen on :data:`TRAIN_SEEDS`; results are reported on :data:`TEST_SEEDS`.

Where it lives: the draw, the factors and the split in :mod:`~sessions.synthetic.random_draw`; building the scene
of a draw (motion, exit, boards, distractors, light, shake) in :mod:`~sessions.synthetic.random_build`; here the
sequence that renders it (:class:`RandomSequence`: the camera shake, the ToF depth, the timeline and factor
bands) and ``scene.json``. Every public name of the three is importable from here.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sessions.frames import Frame, GTState
from sessions.readers.ctrack import write_sequence
from sessions.synthetic.geometry import rasterise
from sessions.synthetic.kinect import HEIGHT, WIDTH, KinectParams, bank_slice
from sessions.synthetic.random_build import FloatArray, RandomPlan, build_scene
from sessions.synthetic.random_draw import (
    DEFAULT_FRAMES,
    EDGES,
    FACTORS,
    KINECT_V1,
    LIGHTS,
    MAX_OCCLUSIONS,
    MOTIONS,
    NAME,
    SIZE_BANDS_PX,
    SPEED_BANDS_PX,
    TEST_SEEDS,
    TOF,
    TRAIN_SEEDS,
    ExitDraw,
    Factor,
    OcclusionDraw,
    RandomDraw,
    band_of,
    draw_of,
    draw_scene,
    list_factors,
    split_of,
)
from sessions.synthetic.scenarios import (
    FAMILIES,
    RECIPES,
    SEQUENCE_TYPES,
    PlaneTrack,
    ScenarioSpec,
)
from sessions.synthetic.sequence import RenderedFrame, SyntheticSequence, make_scenario
from sessions.synthetic.tof import ToFParams, measure_tof_depth
from tracker.params import to_dict

__all__ = [
    "DEFAULT_FRAMES", "EDGES", "FACTORS", "KINECT_V1", "LIGHTS", "MAX_OCCLUSIONS", "MOTIONS", "NAME", "SCENE_FORMAT",
    "SCENE_VERSION", "SIZE_BANDS_PX", "SPEED_BANDS_PX", "TEST_SEEDS", "TOF", "TRAIN_SEEDS", "ExitDraw", "Factor",
    "OcclusionDraw", "RandomDraw", "RandomPlan", "RandomSequence", "draw_of", "draw_scene", "list_factors",
    "scene_factors", "scene_json", "split_of", "write_random_scene",
]

SCENE_FORMAT, SCENE_VERSION = "ctrack.random-scene", 1
# The noise stream of the ToF model (the base sequence uses streams 1–4).
_STREAM_TOF = 5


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
            "speed": band_of(self.timeline["speed_p95_px_per_frame"], SPEED_BANDS_PX, bands["speed"]),
            "size": band_of(d.size_px, SIZE_BANDS_PX, bands["size"]),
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


def scene_factors(folder: Path | str) -> dict[str, str] | None:
    """The factor bands of a written random scene, from the ``scene.json`` beside it (None: no such file,
    or not one of ours), so a table over written scenes breaks SR down as over ``random:`` specs does.
    A damaged one is a one-line ValueError naming the file and the field."""
    path = Path(folder) / "scene.json"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read it ({err})") from None
    try:
        record = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err.msg}, line {err.lineno})") from None
    if not isinstance(record, dict) or record.get("format") != SCENE_FORMAT:
        return None
    factors = record.get("factors")
    if not isinstance(factors, dict) or not all(isinstance(v, str) for v in factors.values()):
        raise ValueError(f"{path}: field 'factors': expected an object of factor → band strings")
    return factors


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
RECIPES[NAME] = build_scene
SEQUENCE_TYPES[NAME] = RandomSequence
