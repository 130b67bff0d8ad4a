"""The randomised scene family (issue 22): each factor is drawn as stated, scene.json tells the truth about which
frames what happens on, the same seed gives the same bytes, the split is what the docs say, and ``ctrack table``
breaks SR down by factor.

Scenes are short (``FRAMES``) so the tests stay fast; events are placed at fractions of the length, so they are
all there. Seeds are found by their draw (:func:`draw_of`, cheap), so the tests follow the draw if it changes.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.jobs.inputs import scenario_specs
from sessions.frames import GTState
from sessions.records import read_records
from sessions.synthetic import FAMILIES, SCENARIOS, make_scenario
from sessions.synthetic.random_scene import (
    FACTORS,
    MOTIONS,
    TEST_SEEDS,
    TOF,
    TRAIN_SEEDS,
    RandomDraw,
    RandomSequence,
    draw_of,
    list_factors,
    split_of,
    write_random_scene,
)

REPO = Path(__file__).resolve().parents[1]
FRAMES = 120
W, H = 640, 480


def _seed(pred: Callable[[RandomDraw], bool], start: int = 0) -> int:
    for seed in range(start, start + 500):
        if pred(draw_of(seed)):
            return seed
    raise AssertionError("no seed in 500 draws has the wanted factors")


def _scene(pred: Callable[[RandomDraw], bool], frames: int = FRAMES) -> RandomSequence:
    seq = make_scenario("random", _seed(pred), frames)
    assert isinstance(seq, RandomSequence)
    return seq


def _frames(ranges: list[list[int]]) -> set[int]:
    return {f for a, b in ranges for f in range(a, b + 1)}


def _centre(seq: RandomSequence, i: int) -> np.ndarray:
    return seq.target_view(i).corners_px.mean(axis=0)


def _quiet(d: RandomDraw) -> bool:
    """No events, shake or distractors: what is left is the motion itself."""
    return not d.occlusions and d.exit is None and d.shake_deg == 0 and not d.distractors


# ---------------------------------------------------------------- the draw


@pytest.mark.slow
def test_draw_of_is_the_scene_draw_and_the_length_does_not_change_it() -> None:
    for seed in (0, 7, 1003):
        a, b = make_scenario("random", seed, 40), make_scenario("random", seed, 90)
        assert a.draw == b.draw == draw_of(seed)  # type: ignore[attr-defined]
        assert a.ground_truth[0] == b.ground_truth[0]  # trackers start on the same frame 0
    assert draw_of(1) != draw_of(2)


def test_every_factor_value_is_drawn_and_ranges_hold() -> None:
    draws = [draw_of(s) for s in range(300)]
    assert {d.motion for d in draws} == set(MOTIONS)
    assert {len(d.occlusions) for d in draws} == {0, 1, 2, 3}
    assert {d.exit is not None for d in draws} == {True, False}
    assert {d.depth_model for d in draws} == {"kinect-v1", TOF}
    assert {d.distractors for d in draws} == {(), ("colour",), ("depth",), ("colour", "depth")}
    assert {d.light for d in draws} == {"none", "slow", "abrupt"}
    assert all(20 <= d.size_px <= 250 for d in draws)
    assert min(d.size_px for d in draws) < 30 and max(d.size_px for d in draws) > 200
    for d in draws:
        assert 0.5 <= d.scale_end <= 2.0
        assert (d.scale_end == 1.0) == (d.motion != "towards-away")
        if d.motion == "towards-away":
            assert abs(np.log(d.scale_end)) >= np.log(1.25) - 1e-9
        assert d.shake_deg == 0 or 0.15 <= d.shake_deg <= 0.8
        for o in d.occlusions:
            assert o.kind in ("full", "partial") and o.side in ("left", "right", "top", "bottom")
            assert 0.1 <= o.distance_m <= 1.0 and 6 <= o.speed_px <= 30
        if d.exit is not None:
            assert d.exit.edge in ("left", "right", "top", "bottom")
    assert any(d.exit is not None and d.exit.reentry_edge != d.exit.edge for d in draws)


# ---------------------------------------------------------------- each factor as stated (table-driven)


def _check_towards_away(seq: RandomSequence) -> None:
    z = np.array(seq.target_depth_m)
    # The box scales ∝ 1/z: by scale_end from frame 0 to the end of the approach.
    assert z[0] / z[-1] == pytest.approx(seq.draw.scale_end, rel=0.02)
    first, last = seq.ground_truth[0].box_xywh, seq.ground_truth[-1].box_xywh
    assert first is not None and last is not None
    assert np.sqrt(last.w * last.h / (first.w * first.h)) == pytest.approx(seq.draw.scale_end, rel=0.2)


def _check_size(seq: RandomSequence) -> None:
    gt = seq.ground_truth[0].box_xywh
    assert gt is not None  # fully in view at frame 0
    # The drawn size is the fronto-parallel larger side; rotation (≤ 15° roll, ≤ 30° yaw) changes the box a little.
    assert 0.75 * seq.draw.size_px <= max(gt.w, gt.h) <= 1.45 * seq.draw.size_px


def _check_fast(seq: RandomSequence) -> None:
    speed = np.hypot(*np.diff(np.array([_centre(seq, i) for i in range(len(seq))]), axis=0).T)
    assert speed.max() >= 0.95 * seq.draw.peak_speed_px


def _runs_of_stillness(seq: RandomSequence) -> int:
    speed = np.hypot(*np.diff(np.array([_centre(seq, i) for i in range(len(seq))]), axis=0).T)
    still, best, run = speed < 0.05, 0, 0
    for s in still:
        run = run + 1 if s else 0
        best = max(best, run)
    return best


def _check_stop_and_go(seq: RandomSequence) -> None:
    assert _runs_of_stillness(seq) >= 8


def _check_random(seq: RandomSequence) -> None:
    assert _runs_of_stillness(seq) < 3


def _check_exit(seq: RandomSequence) -> None:
    e = seq.timeline["exit"]
    outside = sorted(_frames(e["outside_frames"]))
    assert outside, "the target never left the view"
    a, b = e["frames"]
    assert a <= outside[0] and outside[-1] <= b
    # GT is absent exactly on the frames where no outline pixel is in the image (the scene has no occlusion).
    empty = {i for i in range(len(seq)) if not seq.target_outline_mask(i).any()}
    absent = {i for i, g in enumerate(seq.ground_truth) if g.state is GTState.ABSENT}
    assert absent == empty == set(outside)
    # It left through the drawn edge and came back through the drawn re-entry edge.
    beyond = {"left": lambda c: c[0] < 0, "right": lambda c: c[0] > W, "top": lambda c: c[1] < 0,
              "bottom": lambda c: c[1] > H}
    assert beyond[e["edge"]](_centre(seq, outside[0]))
    assert beyond[e["reentry_edge"]](_centre(seq, outside[-1]))
    assert seq.ground_truth[outside[-1] + 1].state is GTState.BOX


def _check_occlusions(seq: RandomSequence) -> None:
    occ = seq.timeline["occlusions"]
    assert len(occ) == len(seq.draw.occlusions) >= 1
    for o in occ:
        covering = _frames(o["covering_frames"])
        assert covering, f"board {o['board']} never covers the target"
        first, last = o["frames"]
        assert first <= min(covering) and max(covering) <= last
        # Rendered: where scene.json says the board covers the target, its label is inside the target's outline;
        # outside its frames it is nowhere over the target.
        for i in sorted(covering)[:: max(len(covering) // 3, 1)]:
            over = seq.render(i).labels[seq.target_outline_mask(i)]
            assert (over == o["label"]).any(), f"frame {i}: board {o['board']} not over the target"
        for i in (max(first - 2, 0), min(last + 2, len(seq) - 1)):
            if not first <= i <= last:
                assert not (seq.render(i).labels[seq.target_outline_mask(i)] == o["label"]).any()
        hidden = _frames(o["target_hidden_frames"])
        if o["kind"] == "full":
            assert hidden, f"full board {o['board']} never hides the whole target"
            assert all(seq.ground_truth[i].state is GTState.ABSENT for i in hidden)
        else:
            assert 0 < o["max_covered_fraction"] < 1
        assert 0.1 - 1e-9 <= o["distance_in_front_m"] <= 1.0 + 1e-9 or o["distance_in_front_m"] < 0.1
        board = seq.scene.occluders[o["board"] - 1]
        assert np.all(board.centre_m[:, 2] < np.min(np.array(seq.target_depth_m)[first:last + 1]))


def _check_distractors(seq: RandomSequence) -> None:
    dis = seq.timeline["distractors"]
    assert [d["kind"] for d in dis] == list(seq.draw.distractors)
    target = seq.scene.target
    for d in dis:
        track = next(t for t in seq.scene.occluders if t.label == d["label"])
        behind = track.centre_m[:, 2] - target.centre_m[:, 2]
        if d["kind"] == "colour":
            # The target's own texture (rotated): the same colours.
            assert np.allclose(track.texture.levels[0].mean(axis=(0, 1)), target.texture.levels[0].mean(axis=(0, 1)))
            assert np.all(behind > 0.05)
        else:
            assert np.all((behind > 0.0) & (behind <= 0.12 + 1e-6))
        assert (seq.render(0).labels == d["label"]).any() or (seq.render(len(seq) // 2).labels == d["label"]).any()


def _check_abrupt_light(seq: RandomSequence) -> None:
    t0, t1 = seq.timeline["light_change_frames"]
    gain = seq.scene.gain
    assert abs(gain[t1 + 1] - gain[t0 - 1]) >= 0.15 - 1e-9
    assert np.all(np.abs(np.diff(gain[: t0 - 1])) < 1e-9)
    before, after = seq.render(t0 - 2).colour_bgr.mean(), seq.render(t1 + 2).colour_bgr.mean()
    assert np.sign(after - before) == np.sign(gain[t1 + 1] - gain[t0 - 1])


def _check_shake(seq: RandomSequence) -> None:
    rot = seq.scene.background.rot
    angles = np.degrees(np.arccos(np.clip((np.trace(rot @ rot[0].T, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    # Each axis jitters within ±a (roll ±0.3a), so two frames differ by at most 2a·√(1 + 1 + 0.09).
    assert 0.05 < angles.max() <= 2 * np.sqrt(2.09) * seq.draw.shake_deg + 1e-6
    assert not np.array_equal(seq.render(1).colour_bgr[:40, :40], seq.render(2).colour_bgr[:40, :40])


def _check_no_shake(seq: RandomSequence) -> None:
    rot = seq.scene.background.rot
    assert np.array_equal(rot, np.broadcast_to(rot[0], rot.shape))


def _check_kinect_v1(seq: RandomSequence) -> None:
    depth = seq.render(0).depth_m
    valid = depth > 0
    steps = (1.0 / depth[valid]) / seq.kinect.inv_depth_step_per_m
    assert np.allclose(steps, np.rint(steps), atol=1e-2)  # quantised in disparity
    assert (~valid).mean() > 0.001  # shadow and edge holes


def _check_tof(seq: RandomSequence) -> None:
    frame = seq.render(0)
    depth, true_z = frame.depth_m, frame.true_depth_m
    valid = depth > 0
    assert np.allclose(depth[valid] * 1000, np.rint(depth[valid] * 1000), atol=1e-2)  # 1 mm steps
    err = np.abs(depth - true_z)[valid & (frame.labels == 0)]
    assert np.median(err) < 0.01  # mm-level noise on the background, far below Kinect v1's at 3–4 m
    # Flying pixels: at the target's edge, readings between the target's depth and the background's.
    z_t, z_b = seq.target_depth_m[0], float(np.median(true_z[frame.labels == 0]))
    mid = (depth > z_t + 0.15) & (depth < z_b - 0.15) & (frame.labels <= 1)
    assert mid.sum() >= 3


FACTOR_CASES: list[tuple[str, Callable[[RandomDraw], bool], Callable[[RandomSequence], None]]] = [
    ("towards-away", lambda d: d.motion == "towards-away" and abs(np.log(d.scale_end)) > 0.3, _check_towards_away),
    ("size small", lambda d: d.size_px < 40 and d.exit is None, _check_size),
    ("size large", lambda d: d.size_px > 150 and d.exit is None, _check_size),
    ("fast", lambda d: d.motion == "fast" and _quiet(d), _check_fast),
    ("stop-and-go", lambda d: d.motion == "stop-and-go" and _quiet(d), _check_stop_and_go),
    ("random (never still)", lambda d: d.motion == "random" and _quiet(d), _check_random),
    ("exit", lambda d: d.exit is not None and not d.occlusions and d.exit.reentry_edge != d.exit.edge, _check_exit),
    ("exit, same edge", lambda d: d.exit is not None and not d.occlusions and d.exit.reentry_edge == d.exit.edge,
     _check_exit),
    ("occlusions full", lambda d: len(d.occlusions) >= 2 and all(o.kind == "full" for o in d.occlusions),
     _check_occlusions),
    ("occlusions partial", lambda d: len(d.occlusions) >= 2 and all(o.kind == "partial" for o in d.occlusions),
     _check_occlusions),
    ("occlusions mixed, shaken", lambda d: len(d.occlusions) == 3 and d.shake_deg > 0.4, _check_occlusions),
    ("distractors", lambda d: d.distractors == ("colour", "depth"), _check_distractors),
    ("abrupt light", lambda d: d.light == "abrupt", _check_abrupt_light),
    ("shake", lambda d: d.shake_deg > 0.5, _check_shake),
    ("no shake", lambda d: d.shake_deg == 0, _check_no_shake),
    ("kinect-v1", lambda d: d.depth_model == "kinect-v1", _check_kinect_v1),
    ("tof", lambda d: d.depth_model == TOF and 60 < d.size_px < 200, _check_tof),
]


@pytest.mark.slow
@pytest.mark.parametrize("case", FACTOR_CASES, ids=[c[0] for c in FACTOR_CASES])
def test_factor_is_drawn_as_stated(case: tuple[str, Callable, Callable]) -> None:
    _, pred, check = case
    check(_scene(pred))


@pytest.mark.slow
def test_timeline_agrees_with_the_ground_truth() -> None:
    seq = _scene(lambda d: len(d.occlusions) >= 2 and d.exit is not None)
    tl = seq.timeline
    absent = {i for i, g in enumerate(seq.ground_truth) if g.state is GTState.ABSENT}
    assert _frames(tl["absent_frames"]) == absent == _frames(tl["outside_frames"]) | _frames(tl["hidden_frames"])
    assert seq.ground_truth[0].state is GTState.BOX
    assert set(seq.factors) == {f.name for f in FACTORS}
    assert all(seq.factors[f.name] in f.bands for f in FACTORS)


# ---------------------------------------------------------------- files, split, CLI


@pytest.mark.slow
def test_same_seed_same_bytes_and_scene_json(tmp_path: Path) -> None:
    seed = _seed(lambda d: d.exit is not None and len(d.occlusions) >= 1)
    a = write_random_scene(tmp_path / "a", seed, frames=32)
    b = write_random_scene(tmp_path / "b", seed, frames=32)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert Path("scene.json") in files and len(files) > 60
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    scene = json.loads((a / "scene.json").read_text())
    assert scene["seed"] == seed and scene["frames"] == 32 and scene["split"] == split_of(seed)
    assert scene["draw"]["exit"]["edge"] == draw_of(seed).exit.edge  # type: ignore[union-attr]
    assert len(scene["timeline"]["occlusions"]) == len(draw_of(seed).occlusions)
    assert json.loads((a / "sequence.json").read_text())["source"]["depth_model"] == draw_of(seed).depth_model
    other = write_random_scene(tmp_path / "c", seed + 1, frames=32)
    assert (other / "scene.json").read_bytes() != (a / "scene.json").read_bytes()


def test_split_is_what_the_docs_say() -> None:
    assert (TRAIN_SEEDS.start, TRAIN_SEEDS.stop) == (0, 100) and (TEST_SEEDS.start, TEST_SEEDS.stop) == (1000, 1100)
    assert not set(TRAIN_SEEDS) & set(TEST_SEEDS)
    for doc in (REPO / "README.md", REPO / "docs" / "experiments.md"):
        text = doc.read_text()
        m = re.search(r"train seeds (\d+)–(\d+), test seeds (\d+)–(\d+)", text)
        assert m, f"{doc.name} does not state the split"
        assert [int(g) for g in m.groups()] == [TRAIN_SEEDS[0], TRAIN_SEEDS[-1], TEST_SEEDS[0], TEST_SEEDS[-1]]
    assert split_of(0) == "train" and split_of(99) == "train" and split_of(1000) == "test" and split_of(500) == "other"


def test_list_factors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["synth", "random", "--list-factors"]) == 0
    out = capsys.readouterr().out
    assert out.strip() == list_factors()
    assert "train seeds 0–99, test seeds 1000–1099" in out
    for f in FACTORS:
        line = next(ln for ln in out.splitlines() if ln.startswith(f.name + " "))
        assert f.drawn in line
        assert f"bands: {', '.join(f.bands)}" in out
    for text in ("0.1–1.0 m", "20–250 px", "×0.5–×2", "flying pixels", "left | right | top | bottom"):
        assert text in out


def test_random_is_a_family_not_one_of_the_five() -> None:
    assert "random" in FAMILIES and "random" not in SCENARIOS
    with pytest.raises(ValueError, match="random"):
        make_scenario("nosuch")


@pytest.mark.parametrize(("text", "expected"), [
    ("random:7", ["synth:random:7"]),
    ("random:3-5,note", ["synth:random:3", "synth:random:4", "synth:random:5", "synth:note"]),
    ("random:test", [f"synth:random:{s}" for s in TEST_SEEDS]),
    ("random:train", [f"synth:random:{s}" for s in TRAIN_SEEDS]),
    ("all", [f"synth:{n}" for n in SCENARIOS]),
    ("glove2:4", ["synth:glove2:4"]),
])
def test_scenario_specs(text: str, expected: list[str]) -> None:
    assert scenario_specs(text) == expected


@pytest.mark.parametrize(("text", "message"), [
    ("random:9-3", "empty seed range"),
    ("random:x", "bad seeds"),
    ("nosuch:1", "unknown scenario 'nosuch'"),
    ("note:test", "bad seeds"),
])
def test_scenario_specs_errors(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        scenario_specs(text)


@pytest.mark.slow
def test_a_table_over_written_scenes_breaks_sr_down_as_over_specs(capsys: pytest.CaptureFixture[str],
                                                                 tmp_path: Path) -> None:
    """Scenes rendered once with `ctrack synth random --out` are what a tuning loop tables again and again."""
    written = [str(write_random_scene(tmp_path / f"r{s}", s, 30)) for s in (0, 1)]
    assert main(["table", "--trackers", "static", *written, "--json", "--workers", "1"]) == 0
    from_folders = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert main(["table", "--trackers", "static", "--scenarios", "random:0-1", "--frames", "30", "--json",
                 "--workers", "1"]) == 0
    from_specs = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert from_folders["format"] == "ctrack.table.breakdown" and from_folders["rows"] == from_specs["rows"]
    (Path(written[1]) / "scene.json").write_text("{not json")
    assert main(["table", "--trackers", "static", *written, "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scene.json: not JSON" in err[0] and written[1] in err[0]


@pytest.mark.slow
def test_table_breaks_sr_down_by_factor(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["table", "--trackers", "static", "--scenarios", "random:0-2,note", "--frames", "30", "--json",
                 "--workers", "1"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "t.jsonl").write_text(text)
    assert len(read_records(tmp_path / "t.jsonl")) == 4  # the breakdown line holds no run (ctrack report reads these)
    lines = [json.loads(ln) for ln in text.splitlines()]
    cells, tail = lines[:-1], lines[-1]
    assert [c["sequence"] for c in cells] == ["random_s0", "random_s1", "random_s2", "note_s0"]
    assert "factors" not in cells[3]
    assert tail["format"] == "ctrack.table.breakdown"
    rows = tail["rows"]
    assert rows[0]["factor"] == "all" and rows[0]["scenes"] == 3
    sr = {c["sequence"]: c["sr"]["mean"] for c in cells}
    for f in FACTORS:
        mine = [r for r in rows if r["factor"] == f.name]
        assert sum(r["scenes"] for r in mine) == 3
        for r in mine:
            scenes = [c["sequence"] for c in cells[:3] if c["factors"][f.name] == r["value"]]
            assert r["scenes"] == len(scenes)
            assert r["sr"]["static"] == pytest.approx(np.mean([sr[s] for s in scenes]))
    # The text table shows the same rows.
    assert main(["table", "--trackers", "static", "--scenarios", "random:1", "--frames", "30", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^occlusions\s+\d\s+1\s+\d", out, re.M) and "depth model" in out
