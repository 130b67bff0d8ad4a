"""app.tuning.feedback_view: series, transitions, Table 1 HTML, timeline strip, threshold lines.

Records are produced by the real state machine (tracker.feedback's pure functions) from scripted
measurements, so the view is tested against the same record the rgbd tracker emits.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from app.tuning import feedback_view as fv
from tracker.feedback import (
    ALL_CELLS,
    POLICY,
    Cell,
    Evidence,
    FeedbackParams,
    FeedbackRecord,
    MachineState,
    Mode,
    Report,
    RowSource,
    actions_for,
    cell_of,
    next_state,
    row_for,
)
from tracker.types import BoxXYWH, FrameRecord

# Fixed thresholds (not the tuned defaults, which move as rgbd is tuned): the tests' numbers refer to these.
P = FeedbackParams(lambda0_px=10.0, lambda1_px=30.0, eps0_px=25.0, delta0=0.25, delta1=0.5)
GAMMA0 = 30.0  # CT search radius the scripted records use (px)


def _record(**values) -> FeedbackRecord:
    """A FeedbackRecord from the values the view reads; fields added to the record later that the
    view does not use yet get neutral values (False / None / 0), so this helper survives additions."""
    neutral = {}
    for f in dataclasses.fields(FeedbackRecord):
        if f.name not in values and f.default is not dataclasses.MISSING:
            neutral[f.name] = f.default
        elif f.name not in values:
            ann = str(f.type)
            neutral[f.name] = False if ann == "bool" else None if "None" in ann else 0
    return FeedbackRecord(**values, **neutral)


def scripted(evidence: list[Evidence], params: FeedbackParams = P, start: int = 0) -> list[FrameRecord]:
    """FrameRecords with FeedbackRecords, as rgbd would emit for these measures."""
    state, prev_row, out = MachineState(), None, []
    for k, ev in enumerate(evidence):
        cell = cell_of(ev, params)
        row = row_for(cell)
        new, event = next_state(state, row, ev, params)
        acts = actions_for(row, new.mode, event, params)
        fb = _record(
            ct_measured_xy=(100.0 + k, 50.0), ct_xy=(100.0 + k, 50.0), vrv_xy=(101.0 + k, 50.0),
            vrv_prev_xy=(100.0 + k, 50.0), d_cd_px=ev.d_cd_px, d_d_px=ev.d_d_px, s_hist=ev.s_hist,
            target_depth_m=1.5, depth_ratio=ev.depth_ratio, ct_best_score=3.0, ct_score_ratio=ev.ct_score_ratio,
            cell=(cell.cd, cell.dd, cell.sh), row_id=row.row_id, row_source=row.source, prev_row_id=prev_row,
            mode=new.mode, prev_mode=state.mode, event=event, radius_px=GAMMA0,
            alpha=acts.alpha_factor, beta=acts.beta_factor, n_candidates=100,
            classifier_updated=acts.update_classifier, vrv_reset=acts.reset_vrv, reinitialised=acts.reinitialise,
            next_radius_px=GAMMA0 * acts.radius_factor, box_wh=(20.0, 20.0), scale=1.0,
            frames_since_failure=new.frames_since_failure,
        )
        box = BoxXYWH(90.0 + k, 40.0, 20.0, 20.0) if acts.report_target else None
        out.append(FrameRecord(start + k, box, 3.0, 1.0, fb))
        state, prev_row = new, row.row_id
    return out


GOOD = Evidence(2.0, 1.0, 0.05)
MID_CD = Evidence(15.0, 1.0, 0.05)  # λ0 ≤ d_CD < λ1 → row 2
OCCLUDED = Evidence(40.0, 30.0, 0.7)  # all worst → row 9, lost


def test_series_collects_measures_rows_and_lost():
    recs = scripted([GOOD, GOOD, MID_CD, OCCLUDED, OCCLUDED], start=3)
    s = fv.FeedbackSeries.from_records(recs, 10)
    assert s.covered.tolist() == [False] * 3 + [True] * 5 + [False] * 2
    assert s.row_id[3:8].tolist() == [1, 1, 2, 9, 9]
    assert s.lost[3:8].tolist() == [False, False, False, True, True]
    assert np.isnan(s.d_cd[0]) and s.d_cd[5] == 15.0 and s.s_hist[6] == 0.7
    assert s.row_counts() == {1: 2, 2: 1, 9: 2}


def test_series_rejects_record_outside_sequence():
    with pytest.raises(ValueError, match="frame 12"):
        fv.FeedbackSeries.from_records(scripted([GOOD], start=12), 10)


def test_series_ignores_records_of_other_trackers():
    recs = [FrameRecord(0, BoxXYWH(0, 0, 5, 5), 1.0, 1.0, None)]
    s = fv.FeedbackSeries.from_records(recs, 2)
    assert not s.covered.any() and fv.transitions(s, P) == []


def test_transitions_name_the_crossed_threshold():
    recs = scripted([GOOD, MID_CD, GOOD, Evidence(40.0, 1.0, 0.05)])
    tr = fv.transitions(fv.FeedbackSeries.from_records(recs, 4), P)
    assert [(t.frame, t.from_row, t.to_row) for t in tr] == [(1, 1, 2), (2, 2, 1), (3, 1, 3)]
    assert "d_CD 15 rose above λ0 = 10" in tr[0].why
    assert "fell below λ0 = 10" in tr[1].why
    # Two boundaries at once: both are named.
    assert "rose above λ0 = 10, λ1 = 30" in tr[2].why


def test_transitions_report_mode_change():
    recs = scripted([GOOD, OCCLUDED])
    (t,) = fv.transitions(fv.FeedbackSeries.from_records(recs, 2), P)
    assert t.from_mode is Mode.TRACKING and t.to_mode is Mode.LOST
    assert "tracking→lost" in t.label and t.to_row == 9


def test_moving_a_threshold_changes_the_rows_and_transitions():
    # The same measures under a larger λ0: d_CD = 15 is now "agree", so row 2 never fires.
    ev = [GOOD, MID_CD, GOOD]
    wide = dataclasses.replace(P, lambda0_px=20.0)
    assert fv.FeedbackSeries.from_records(scripted(ev), 3).row_id.tolist() == [1, 2, 1]
    assert fv.FeedbackSeries.from_records(scripted(ev, wide), 3).row_id.tolist() == [1, 1, 1]
    assert fv.transitions(fv.FeedbackSeries.from_records(scripted(ev, wide), 3), wide) == []


def test_table1_has_all_cells_marks_paper_and_rule_and_highlights_current():
    page = fv.table1_html(Cell(1, 0, 0), counts={2: 7})
    cells = re.findall(r'<td class="(ctrack-cell(?:-current)?)" data-row="(\d+)"', page)
    assert len(cells) == 18
    assert sorted(int(r) for _, r in cells) == list(range(1, 19))
    assert [r for c, r in cells if c == "ctrack-cell-current"] == ["2"]
    assert page.count("<sup>P</sup>") == 9 and page.count("<sup>R</sup>") == 9
    assert "7 fr" in page
    # Every cell shows the row that POLICY fires there.
    for cell in ALL_CELLS:
        assert f'data-row="{POLICY[cell].row_id}"' in page
    assert "ctrack-cell-current" not in fv.table1_html(None)


def test_actions_html_shows_the_frame_actions():
    recs = scripted([GOOD, Evidence(2.0, 30.0, 0.05)])  # row 4: reset VR-V, 1.2γ0
    page = fv.actions_html(1, recs[1].detail)
    assert "row</td>" in page and "<b>4 (paper)</b>" in page
    assert "VR-V reset</td><td style=\"font-size:11px\"><b>yes" in page
    assert f"{GAMMA0 * 1.2:.1f} px" in page
    assert "reported box</td><td style=\"font-size:11px\"><b>the tracker&#x27;s" in page
    coasting = dataclasses.replace(recs[1].detail, mode=Mode.LOST, report=Report.LAST_SEEN)
    assert "<b>the last one (target going out of sight)" in fv.actions_html(1, coasting)
    assert "no feedback record" in fv.actions_html(5, None)


def test_severity_orders_rows():
    by_id = {r.row_id: r for r in POLICY.values()}
    assert fv.severity(by_id[1]) == 0 and fv.severity(by_id[6]) == 4 and fv.severity(by_id[9]) == 4
    assert fv.severity(by_id[3]) == 3  # no update
    rule = next(r for r in POLICY.values() if r.source is RowSource.RULE and not r.reinit)
    paper_same = next(r for r in POLICY.values() if r.source is RowSource.PAPER and fv.severity(r) == fv.severity(rule))
    assert fv.row_colour_bgr(rule.row_id) != fv.row_colour_bgr(paper_same.row_id)  # rule rows are drawn darker


def test_timeline_columns_follow_frames_and_frame_at_inverts():
    ev = [GOOD] * 5 + [OCCLUDED] * 5
    recs = scripted(ev)
    s = fv.FeedbackSeries.from_records(recs, 10)
    img = fv.timeline_image(s, None, None, width=100, height=40)
    assert img.shape == (40, 100, 3) and img.dtype == np.uint8
    top = img[2]
    assert tuple(top[10]) == fv.row_colour_bgr(1)
    assert tuple(top[90]) != tuple(top[10])  # lost frames differ from row 1
    for x in (0, 37, 49, 50, 99):
        assert fv.frame_at((x + 0.5) / 100, 10) == (x * 10) // 100
    assert fv.frame_at(-0.2, 10) == 0 and fv.frame_at(1.0, 10) == 9


def test_timeline_overlays_absent_gt_iou_and_cursor():
    s = fv.FeedbackSeries.from_records(scripted([GOOD] * 10), 10)
    absent = np.zeros(10, dtype=bool)
    absent[7:] = True
    plain = fv.timeline_image(s, None, None, width=100, height=40)
    img = fv.timeline_image(s, None, absent, width=100, height=40)
    assert (img[-2, 75] > 200).all() and not (img[-2, 20] > 200).all()
    with_iou = fv.timeline_image(s, np.linspace(0, 1, 10), None, width=100, height=40)
    assert (with_iou != plain).any()
    cur = fv.timeline_image(s, None, None, width=100, height=40, cursor=4)
    changed = np.flatnonzero((cur != plain).any(axis=(0, 2)))
    assert changed.min() >= 38 and changed.max() <= 51


def test_threshold_lines_follow_params_not_the_run():
    s = fv.FeedbackSeries.from_records(scripted([GOOD, MID_CD]), 2)
    moved = dataclasses.replace(P, lambda0_px=12.5, delta1=0.9)
    cd, dd, sh = fv.threshold_lines(s, moved)
    assert cd.thresholds == (("λ0", 12.5), ("λ1", P.lambda1_px))
    assert dd.thresholds == (("ε0", P.eps0_px),)
    assert sh.thresholds[1] == ("δ1", 0.9)
    x, values, l0, l1 = fv.plot_arrays(cd)
    assert x.tolist() == [0.0, 1.0] and values.tolist() == [2.0, 15.0]
    assert l0.tolist() == [12.5, 12.5] and l1.tolist() == [P.lambda1_px] * 2


def test_cells_fired():
    s = fv.FeedbackSeries.from_records(scripted([GOOD, MID_CD, GOOD]), 3)
    assert fv.cells_fired(s) == {Cell(0, 0, 0), Cell(1, 0, 0)}


def test_a_measure_declared_in_tracker_feedback_shows_up_in_the_view(monkeypatch):
    # The view names no measure or boundary: one more declared threshold is one more line, from one edit.
    from tracker import feedback as fbk

    extra = fbk.Measure("cd", "depth_ratio", "z_ratio", "×", ("recover_depth_tol",))
    monkeypatch.setattr(fbk, "MEASURES", (*fbk.MEASURES, extra))
    s = fv.FeedbackSeries.from_records(scripted([GOOD, MID_CD]), 2)
    plots = fv.threshold_lines(s, P)
    assert [p.title for p in plots] == ["d_CD", "d_D", "s_hist", "z_ratio"]
    assert plots[-1].unit == "×" and plots[-1].thresholds == (("recover_depth_tol", P.recover_depth_tol),)
    assert s.measures["depth_ratio"].shape == (2,)


def test_frame_marker_is_a_bar_at_the_frame_wide_enough_to_see_on_a_long_sequence():
    m = fv.frame_marker(4, 10, 7.5)
    assert np.flatnonzero(m).tolist() == [4, 5] and m[4] == 7.5 and np.isfinite(m).all()
    assert np.flatnonzero(fv.frame_marker(9, 10, 1.0)).tolist() == [8, 9]  # the last frame: moved left
    assert np.flatnonzero(fv.frame_marker(1000, 3000, 1.0)).tolist() == list(range(1000, 1021))
    assert not fv.frame_marker(-1, 10, 1.0).any() and not fv.frame_marker(0, 1, 1.0).any()
