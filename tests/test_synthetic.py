"""Synthetic Kinect scenarios: determinism, exact GT, the depth model, and each scenario's challenge.

Kept fast: short sequences (``frames=`` 30–60), few rendered frames; GT-only checks construct a
sequence without rendering it (cheap).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.frames import GTState
from sessions.readers.ctrack import CtrackSequence, FrameFlags
from sessions.synthetic import (
    LABEL_BACKGROUND,
    LABEL_FIRST_OCCLUDER,
    LABEL_TARGET,
    MIN_FRAMES,
    OUT_OF_VIEW_FRACTION,
    SCENARIOS,
    KinectParams,
    SyntheticSequence,
    make_scenario,
    write_scenario,
)
from sessions.synthetic.geometry import clip_to_rect
from sessions.synthetic.kinect import motion_kernel

W, H = 640, 480


def _centres(seq: SyntheticSequence) -> np.ndarray:
    """(n, 2) GT box centres, NaN where absent."""
    return np.array([g.box_xywh.centre if g.box_xywh is not None else (np.nan, np.nan) for g in seq.ground_truth])


def _runs(mask: list[bool]) -> list[tuple[int, int]]:
    """(first, last) of each run of True."""
    runs, start = [], None
    for i, m in enumerate([*mask, False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            runs.append((start, i - 1))
            start = None
    return runs


# ------------------------------------------------------------------ API and bad input


def test_registry_lists_the_five_scenarios_with_the_papers_lengths() -> None:
    assert {n: s.default_frames for n, s in SCENARIOS.items()} == {
        "note": 600, "book": 600, "glove1": 600, "glove2": 400, "approach": 300}
    for name, spec in SCENARIOS.items():
        assert spec.name == name and spec.description and spec.challenge


@pytest.mark.slow
def test_default_and_overridden_frame_counts() -> None:
    assert len(make_scenario("glove2")) == 400
    assert len(make_scenario("glove2", frames=45)) == 45


@pytest.mark.slow
def test_frames_have_the_frame_model_types() -> None:
    seq = make_scenario("book", seed=1, frames=MIN_FRAMES)
    f = seq.frame(7)
    assert f.colour_bgr.shape == (H, W, 3) and f.colour_bgr.dtype == np.uint8
    assert f.depth_m is not None and f.depth_m.shape == (H, W) and f.depth_m.dtype == np.float32
    assert np.all(np.isfinite(f.depth_m)) and f.depth_m.min() == 0.0  # holes are 0, never NaN
    assert f.timestamp_s == pytest.approx(7 / 30)
    assert f.gt == seq.ground_truth[7]
    assert seq.has_depth and seq.image_size == (W, H)
    assert len(seq.flags) == len(seq.target_depth_m) == len(seq) == MIN_FRAMES
    assert all(isinstance(fl, FrameFlags) for fl in seq.flags)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"name": "pen"}, "unknown scenario 'pen'; known: note, book"),
        ({"name": "note", "frames": MIN_FRAMES - 1}, f"frames: expected an integer >= {MIN_FRAMES}"),
        ({"name": "note", "seed": -1}, "seed: expected a non-negative integer"),
    ],
)
def test_bad_arguments_raise_clear_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        make_scenario(**kwargs)


def test_missing_texture_folder_names_it(tmp_path) -> None:
    with pytest.raises(DatasetError, match="nowhere.*does not exist"):
        make_scenario("book", texture_dir=tmp_path / "nowhere")


def test_frame_index_out_of_range() -> None:
    seq = make_scenario("book", frames=MIN_FRAMES)
    with pytest.raises(IndexError, match="frame 30 out of range 0..29"):
        seq.render(MIN_FRAMES)


# ------------------------------------------------------------------ determinism


@pytest.mark.slow
def test_same_seed_gives_the_same_bytes_in_any_render_order() -> None:
    a = make_scenario("note", seed=3, frames=40)
    b = make_scenario("note", seed=3, frames=40)
    order_a, order_b = [0, 17, 39], [39, 0, 17]  # random access must not depend on what was rendered before
    frames_a = {i: a.render(i) for i in order_a}
    frames_b = {i: b.render(i) for i in order_b}
    for i in order_a:
        assert frames_a[i].colour_bgr.tobytes() == frames_b[i].colour_bgr.tobytes()
        assert frames_a[i].depth_m.tobytes() == frames_b[i].depth_m.tobytes()
    assert a.ground_truth == b.ground_truth and a.flags == b.flags and a.source == b.source


# Scenarios whose event timings are seeded (approach's start and stop are fixed fractions; book has none).
SEEDED_EVENTS = ("note", "glove1", "glove2")


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_different_seeds_give_different_paths_textures_and_timings(name: str) -> None:
    seqs = [make_scenario(name, seed=s, frames=200) for s in (0, 1, 2)]  # construction only: no rendering
    for x, y in [(0, 1), (0, 2), (1, 2)]:
        gap = np.nanmean(np.linalg.norm(_centres(seqs[x]) - _centres(seqs[y]), axis=1))
        assert gap > 30.0, f"seeds {x} and {y}: paths only {gap:.1f} px apart on average"
        assert seqs[x].source["textures"]["target"] != seqs[y].source["textures"]["target"]
        assert seqs[x].source["textures"]["background"] != seqs[y].source["textures"]["background"]
        if name in SEEDED_EVENTS:
            assert seqs[x].scene.events != seqs[y].scene.events
            # The occluder/excursion windows move in time, not just the noise.
            starts = [w[0] for w in seqs[x].scene.events.values()], [w[0] for w in seqs[y].scene.events.values()]
            assert starts[0] != starts[1]
    if name == "note":
        # And the pixels differ by more than noise.
        d = np.abs(seqs[0].render(0).colour_bgr.astype(int) - seqs[1].render(0).colour_bgr.astype(int))
        assert d.mean() > 20


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_the_start_does_not_depend_on_the_length(name: str) -> None:
    """Trackers initialise on frame 0: a short test sequence starts exactly like the full one."""
    short, full = make_scenario(name, seed=6, frames=MIN_FRAMES), make_scenario(name, seed=6)
    assert short.ground_truth[0] == full.ground_truth[0]
    assert short.render(0).colour_bgr.tobytes() == full.render(0).colour_bgr.tobytes()
    assert short.render(0).depth_m.tobytes() == full.render(0).depth_m.tobytes()


@pytest.mark.slow
def test_cache_returns_the_frame_asked_for() -> None:
    seq = make_scenario("glove1", frames=MIN_FRAMES)
    d5 = seq.render(5).depth_m.copy()
    seq.render(6)
    assert np.array_equal(seq.load_depth(5), d5)
    assert not np.array_equal(seq.load_depth(6), d5)
    # Frames handed out are the caller's to draw on, as a reader's decoded images are.
    c6 = seq.load_colour(6)
    c6[:] = 0
    assert seq.load_colour(6).any()


# ------------------------------------------------------------------ exact GT


@pytest.mark.slow
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_gt_box_is_the_rendered_outline_mask_bbox(name: str) -> None:
    """The GT rule: bbox (pixel-edge coordinates) of the pixels whose centre lies in the target's projected
    outline, visible or occluded, inside the image. Checked against the renderer's own masks."""
    seq = make_scenario(name, seed=1, frames=40)
    checked = unoccluded = 0
    for i in range(0, len(seq), 3):
        gt = seq.ground_truth[i]
        outline = seq.target_outline_mask(i)
        visible = seq.render_mask(i)
        assert not np.any(visible & ~outline), f"frame {i}: visible target pixels outside its outline"
        if gt.state is GTState.ABSENT:
            continue
        ys, xs = np.nonzero(outline)
        b = gt.box_xywh
        assert (b.x, b.y, b.x + b.w, b.y + b.h) == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1), f"frame {i}"
        if seq.flags[i].occluded == 0.0:
            # Nothing in front: the renderer's own label map (painter's order + z-test, not the GT code path)
            # shows the whole outline, so the bbox of the pixels it drew as target is the GT box too.
            vy, vx = np.nonzero(visible)
            assert (b.x, b.y, b.x + b.w, b.y + b.h) == (vx.min(), vy.min(), vx.max() + 1, vy.max() + 1), f"frame {i}"
            unoccluded += 1
        # And the rasterised box is the projected outline to within a pixel when nothing clips it.
        corners = seq.target_view(i).corners_px
        if clip_to_rect(corners, W, H).shape[0] == 4 and np.all((corners >= 0) & (corners <= [W, H])):
            lo, hi = corners.min(axis=0), corners.max(axis=0)
            assert np.all(np.abs(np.array([b.x, b.y]) - lo) <= 1.0), f"frame {i}"
            assert np.all(np.abs(np.array([b.x + b.w, b.y + b.h]) - hi) <= 1.0), f"frame {i}"
        checked += 1
    assert checked >= 8 and unoccluded >= 8


@pytest.mark.slow
@pytest.mark.parametrize("name", ["note", "glove1", "glove2"])
def test_absent_exactly_when_no_target_pixel_is_visible(name: str) -> None:
    seq = make_scenario(name, seed=2, frames=40)
    states = [g.state for g in seq.ground_truth]
    assert GTState.ABSENT in states or name == "glove1"
    for i in range(len(seq)):
        visible = seq.render_mask(i)
        if states[i] is GTState.ABSENT:
            assert not visible.any(), f"frame {i}: ABSENT but {visible.sum()} target pixels visible"
        else:
            assert visible.any(), f"frame {i}: has a box but no visible target pixel"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["note", "glove1"])
def test_occluded_flag_is_the_hidden_fraction_of_the_outline(name: str) -> None:
    seq = make_scenario(name, seed=0, frames=40)
    occluded_frames = [i for i, f in enumerate(seq.flags) if 0 < f.occluded]
    assert occluded_frames, "expected occluded frames"
    for i in [0, *occluded_frames[:: max(len(occluded_frames) // 6, 1)]]:
        outline = seq.target_outline_mask(i)
        labels = seq.render(i).labels
        hidden = outline & (labels != LABEL_TARGET)
        assert seq.flags[i].occluded == pytest.approx(hidden.sum() / outline.sum(), abs=1e-12), f"frame {i}"
    assert seq.flags[0].occluded == 0.0  # trackers start on an unoccluded target


def test_out_of_view_rule_is_the_inside_area_fraction() -> None:
    seq = make_scenario("glove2", seed=1, frames=60)
    partial = 0
    for i, (fl, vis) in enumerate(zip(seq.flags, seq.visibility, strict=True)):
        assert fl.out_of_view == (vis.inside_fraction < OUT_OF_VIEW_FRACTION), f"frame {i}"
        if fl.out_of_view and seq.ground_truth[i].state is GTState.BOX:
            partial += 1  # mostly outside but partly visible: keeps its clipped box
            b = seq.ground_truth[i].box_xywh
            assert b.x >= 0 and b.y >= 0 and b.x + b.w <= W and b.y + b.h <= H
    assert any(fl.out_of_view for fl in seq.flags)


# ------------------------------------------------------------------ depth model


@pytest.mark.slow
def test_depth_outside_the_valid_range_reads_zero() -> None:
    # The scenes stay inside 0.5–4.5 m, so narrow the range to see both limits act.
    params = KinectParams(min_depth_m=1.6, max_depth_m=3.0)
    seq = next(s for s in (make_scenario("glove1", seed=k, frames=MIN_FRAMES, kinect=params) for k in range(10))
               if s.scene.background.centre_m[0, 2] > 3.2)
    f = seq.render(0)
    true = f.true_depth_m
    step = params.inv_depth_step_per_m
    far = true > 3.0 * (1 + 4 * step * 3.0)  # beyond the limit by more than the noise can bring back
    near = true < 1.6 * (1 - 4 * step * 1.6)
    assert far.sum() > 1000 and near.sum() > 1000
    assert np.all(f.depth_m[far] == 0) and np.all(f.depth_m[near] == 0)
    valid = f.depth_m > 0
    assert f.depth_m[valid].min() >= 1.6 and f.depth_m[valid].max() <= 3.0


@pytest.mark.slow
def test_depth_is_disparity_quantised_and_its_noise_grows_with_z_squared() -> None:
    params = KinectParams()
    seq = make_scenario("book", seed=4, frames=MIN_FRAMES, kinect=params)
    f = seq.render(0)
    valid = f.depth_m > 0
    # Quantised in inverse depth: 1/Z is a whole number of disparity steps (m/f).
    units = 1.0 / f.depth_m[valid].astype(np.float64) / params.inv_depth_step_per_m
    assert np.max(np.abs(units - np.rint(units))) < 2e-3
    coefs = {}
    for label in (LABEL_TARGET, LABEL_BACKGROUND):
        m = valid & (f.labels == label)
        z = f.true_depth_m[m].astype(np.float64)
        coefs[label] = np.std(f.depth_m[m] - z) / np.mean(z**2)
    # σ_Z / Z² ≈ (m/f)·sqrt(σ_d′² + 1/12) (noise plus rounding) = 1.64e-3 at both depths.
    expected = params.inv_depth_step_per_m * math.sqrt(params.disparity_noise_units**2 + 1 / 12)
    for label, c in coefs.items():
        assert c == pytest.approx(expected, rel=0.2), f"label {label}: σ/Z² = {c:.3g}"
    z_t, z_b = seq.target_depth_m[0], float(seq.scene.background.centre_m[0, 2])
    assert z_b / z_t > 1.5  # the check above spans depths whose squares differ > 2×


def _zero_fraction(depth: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> float:
    cols = cols[(cols >= 0) & (cols < W)]
    return float(np.mean(depth[np.ix_(rows, cols)] == 0))


@pytest.mark.slow
@pytest.mark.parametrize("offset_m", [0.075, -0.075])
def test_ir_shadow_lies_on_the_side_away_from_the_projector(offset_m: float) -> None:
    params = KinectParams(projector_offset_m=offset_m, edge_hole_probability=0.0)
    seq = make_scenario("book", seed=0, frames=MIN_FRAMES, kinect=params)
    f = seq.render(0)
    b = seq.ground_truth[0].box_xywh
    z_t, z_b = seq.target_depth_m[0], float(seq.scene.background.centre_m[0, 2])
    width = params.fx_px * abs(offset_m) * (1 / z_t - 1 / z_b)  # expected band width, px
    assert width > 8
    # Upper half of the target (the forearm holding it is below), its left and right edges per row.
    mask = f.labels == LABEL_TARGET
    rows = np.arange(int(b.y + 0.15 * b.h), int(b.y + 0.45 * b.h))
    rows = rows[mask[rows].any(axis=1)]
    left = np.array([np.flatnonzero(mask[r]).min() for r in rows])
    right = np.array([np.flatnonzero(mask[r]).max() for r in rows])
    band = np.arange(2, int(width) - 2)
    shadow_left = np.mean([np.all(f.depth_m[r, left[k] - band] == 0) for k, r in enumerate(rows)])
    shadow_right = np.mean([np.all(f.depth_m[r, right[k] + band] == 0) for k, r in enumerate(rows)])
    if offset_m > 0:
        assert shadow_left > 0.9 and shadow_right < 0.1
    else:
        assert shadow_right > 0.9 and shadow_left < 0.1
    # The shadow ends where geometry says: just beyond the band the background reads again.
    beyond = (left - int(width) - 3) if offset_m > 0 else (right + int(width) + 3)
    assert np.mean(f.depth_m[rows, beyond] > 0) > 0.8


@pytest.mark.slow
def test_occluders_cast_shadows_too() -> None:
    seq = make_scenario("note", seed=0, frames=60)
    (first, last) = seq.scene.events["full occlusion"]
    i = (first + last) // 2
    f = seq.render(i)
    occ = f.labels == LABEL_FIRST_OCCLUDER
    rows = np.flatnonzero(occ.any(axis=1))[5:-5]
    left = np.array([np.flatnonzero(occ[r]).min() for r in rows])
    assert np.mean(f.depth_m[rows, left - 3] == 0) > 0.9  # left of the board: shadow
    right = np.array([np.flatnonzero(occ[r]).max() for r in rows])
    assert np.mean(f.depth_m[rows, np.minimum(right + 4, W - 1)] == 0) < 0.3  # right: at most edge holes


@pytest.mark.slow
def test_edge_holes_drop_about_the_set_fraction_on_the_lit_side() -> None:
    params = KinectParams(edge_hole_probability=0.5, edge_hole_width_px=2)
    seq = make_scenario("book", seed=0, frames=MIN_FRAMES, kinect=params)
    f = seq.render(0)
    mask = f.labels == LABEL_TARGET
    b = seq.ground_truth[0].box_xywh
    rows = np.arange(int(b.y + 0.15 * b.h), int(b.y + 0.45 * b.h))
    rows = rows[mask[rows].any(axis=1)]
    right = np.array([np.flatnonzero(mask[r]).max() for r in rows])
    band = np.concatenate([f.depth_m[rows, right + d] for d in (-1, 0, 1, 2)])
    assert 0.35 < np.mean(band == 0) < 0.65
    far_inside = f.depth_m[rows, right - 6]
    assert np.mean(far_inside == 0) < 0.02


@pytest.mark.slow
def test_motion_blur_smears_a_fast_target_along_its_motion() -> None:
    # Without sensor noise, so the comparison below is not swamped by it.
    sharp_p = KinectParams(exposure_fraction=0.0, colour_noise_sd=0.0)
    sharp_seq = make_scenario("note", seed=0, frames=60, kinect=sharp_p)
    blur_p = KinectParams(exposure_fraction=0.5, colour_noise_sd=0.0)
    blur_seq = make_scenario("note", seed=0, frames=60, kinect=blur_p)
    c = _centres(sharp_seq)
    velocity = np.diff(c, axis=0)
    i = int(np.nanargmax(np.linalg.norm(velocity, axis=1))) + 1
    assert np.linalg.norm(velocity[i - 1]) > 10
    # Smear = image velocity (central difference of the centre) × exposure fraction.
    dx, dy = (c[i + 1] - c[i - 1]) / 2 * blur_p.exposure_fraction
    kernel = motion_kernel(float(dx), float(dy))
    sharp = sharp_seq.render(i).colour_bgr.astype(np.float32)
    blurred = blur_seq.render(i).colour_bgr.astype(np.float32)
    # Away from the outline, smearing the sharp frame must give the blurred one: both blurs are linear,
    # so they commute with the optics blur and the gain.
    inner = cv2.erode(sharp_seq.render_mask(i).astype(np.uint8), np.ones((kernel.shape[0] + 4,) * 2, np.uint8)) > 0
    assert inner.sum() > 300
    predicted = cv2.filter2D(sharp, -1, kernel)
    assert np.mean(np.abs(predicted - blurred)[inner]) < 1.0
    assert np.mean(np.abs(sharp - blurred)[inner]) > 3 * np.mean(np.abs(predicted - blurred)[inner])
    # Depth and labels are the mid-exposure geometry either way.
    assert np.array_equal(blur_seq.render(i).labels, sharp_seq.render(i).labels)


# ------------------------------------------------------------------ scenario challenges


@pytest.mark.slow
def test_note_has_a_full_occlusion_and_fast_motion() -> None:
    seq = make_scenario("note", seed=5)
    absent = [g.state is GTState.ABSENT for g in seq.ground_truth]
    runs = _runs(absent)
    assert len(runs) == 1 and runs[0][1] - runs[0][0] + 1 >= 20
    assert all(seq.flags[i].occluded == 1.0 and not seq.flags[i].out_of_view for i in range(runs[0][0], runs[0][1] + 1))
    speed = np.linalg.norm(np.diff(_centres(seq), axis=0), axis=1)
    assert 15.0 <= np.nanmax(speed) <= 30.0
    assert np.nanmedian(speed) < 8.0  # fast at times, not all the time


@pytest.mark.slow
def test_glove1_has_partial_occlusions_and_never_leaves_view() -> None:
    seq = make_scenario("glove1", seed=3)
    occ = [f.occluded > 0 for f in seq.flags]
    assert len(_runs(occ)) >= 2
    assert max(f.occluded for f in seq.flags) >= 0.4
    assert not any(f.out_of_view for f in seq.flags)


@pytest.mark.slow
def test_glove2_leaves_the_view_and_comes_back() -> None:
    seq = make_scenario("glove2", seed=3)
    out = [f.out_of_view for f in seq.flags]
    runs = _runs(out)
    assert len(runs) == 1
    first, last = runs[0]
    assert last - first + 1 >= 20
    assert any(seq.ground_truth[i].state is GTState.ABSENT for i in range(first, last + 1))
    back = seq.ground_truth[last + 1 :]
    assert len(back) > 50 and all(g.state is GTState.BOX for g in back)
    assert not any(f.occluded for f in seq.flags)


@pytest.mark.slow
def test_approach_depth_falls_and_the_box_grows_as_one_over_z() -> None:
    seq = make_scenario("approach", seed=2)
    z = np.array(seq.target_depth_m)
    assert z[0] > 3.2 and z[-1] < 1.15 and np.all(np.diff(z) <= 1e-12)
    boxes = np.array([g.box_xywh for g in seq.ground_truth])
    size = np.sqrt(boxes[:, 2] * boxes[:, 3])
    assert size[-1] / size[0] > 2.5
    # Projected size ∝ 1/z: size·z stays constant up to the small rotations and the pixel grid.
    k = size * z
    assert np.std(k) / np.mean(k) < 0.06


@pytest.mark.slow
def test_book_stays_in_view_unoccluded_with_a_small_lighting_change() -> None:
    seq = make_scenario("book", seed=0)
    assert all(g.state is GTState.BOX for g in seq.ground_truth)
    assert not any(f.out_of_view for f in seq.flags)
    assert max(f.occluded for f in seq.flags) < 0.1  # at most the hand holding it
    gain = seq.scene.gain
    assert 0.85 < gain.min() < gain.max() < 1.15 and gain.max() - gain.min() > 0.02


# ------------------------------------------------------------------ ctrack layout


@pytest.mark.slow
def test_write_scenario_round_trips_through_the_ctrack_reader(tmp_path) -> None:
    out = write_scenario("glove2", tmp_path / "g2", seed=1, frames=MIN_FRAMES)
    seq = make_scenario("glove2", seed=1, frames=MIN_FRAMES)
    back = CtrackSequence(out)
    assert len(back) == MIN_FRAMES and back.has_depth and back.fps == 30.0
    assert back.ground_truth == seq.ground_truth
    assert back.flags == seq.flags
    assert back.source["scenario"] == "glove2" and back.source["seed"] == 1
    for i in (0, 13, MIN_FRAMES - 1):
        d_ref, d_back = seq.load_depth(i), back.load_depth(i)
        assert np.array_equal(d_ref == 0, d_back == 0)
        assert np.max(np.abs(d_ref - d_back)) <= 0.0005 + 1e-6  # millimetre PNG
        diff = np.abs(seq.load_colour(i).astype(int) - back.load_colour(i).astype(int))
        assert diff.mean() < 3.0  # JPEG quality 95
