"""Table 1 as data, its completion by rule, the band convention and the feedback state machine."""

from __future__ import annotations

import dataclasses

import pytest

from tracker import registry

from tracker.feedback import (
    ALL_CELLS,
    BAND_PARAMS,
    MEASURES,
    PAPER_ROWS,
    POLICY,
    ROWS_BY_ID,
    TRANSITIONS,
    ROW_CT_AWAY,
    ROW_STEADY,
    Actions,
    Cell,
    Event,
    Evidence,
    FeedbackParams,
    MachineState,
    Mode,
    RowSource,
    actions_for,
    cell_of,
    classify_event,
    decide,
    decision_inputs,
    holding,
    next_mode,
    next_state,
    recovery_evidence,
    row_for,
    transition,
)

P = FeedbackParams(lambda0_px=10.0, lambda1_px=30.0, eps0_px=20.0, delta0=0.2, delta1=0.5)

# A value inside each band of each measure, for P.
CD_VALUES = (4.0, 18.0, 55.0)
DD_VALUES = (3.0, 40.0)
SH_VALUES = (0.05, 0.3, 0.8)

# Cell -> (row id, γ/γ0, α/β adjusted, reset VR-V, reinit, update). Paper rows copied from Table 1 by hand;
# rule rows worked out by hand from the dominance rule in the module docstring.
EXPECTED = {
    (0, 0, 0): (1, 1.0, False, False, False, True),
    (1, 0, 0): (2, 1.2, True, False, False, True),
    (2, 0, 0): (3, 1.5, False, False, False, False),
    (0, 1, 0): (4, 1.2, False, True, False, True),
    (1, 1, 0): (5, 1.5, True, True, False, True),
    (2, 1, 0): (6, None, False, False, True, False),
    (0, 0, 1): (7, 1.2, False, False, False, True),
    (0, 0, 2): (8, 1.5, False, False, False, False),
    (2, 1, 2): (9, None, False, False, True, False),
    (1, 0, 1): (None, 1.2, True, False, False, True),
    (2, 0, 1): (None, 1.5, True, False, False, False),
    (0, 1, 1): (None, 1.2, False, True, False, True),
    (1, 1, 1): (None, 1.5, True, True, False, True),
    (2, 1, 1): (None, None, True, True, True, False),
    (1, 0, 2): (None, 1.5, True, False, False, False),
    (2, 0, 2): (None, 1.5, True, False, False, False),
    (0, 1, 2): (None, 1.5, False, True, False, False),
    (1, 1, 2): (None, 1.5, True, True, False, False),
}


@pytest.mark.parametrize("bands", sorted(EXPECTED))
def test_every_cell_fires_for_inputs_built_to_land_in_it(bands):
    cd, dd, sh = bands
    ev = Evidence(CD_VALUES[cd], DD_VALUES[dd], SH_VALUES[sh])
    cell = cell_of(ev, P)
    assert (cell.cd, cell.dd, cell.sh) == bands
    row = row_for(cell)
    row_id, radius, adjust, reset, reinit, update = EXPECTED[bands]
    assert row.cell == cell
    assert (row.radius_factor, row.adjust_kalman, row.reset_vrv, row.reinit, row.update_classifier) == (
        radius, adjust, reset, reinit, update)
    if row_id is None:
        assert row.source is RowSource.RULE and 10 <= row.row_id <= 18
    else:
        assert row.source is RowSource.PAPER and row.row_id == row_id


def test_policy_is_total_and_each_cell_has_exactly_one_row():
    assert len(ALL_CELLS) == 18 and len(set(ALL_CELLS)) == 18
    assert set(POLICY) == set(ALL_CELLS)
    ids = [POLICY[c].row_id for c in ALL_CELLS]
    assert sorted(ids) == list(range(1, 19))
    assert {r.row_id for r in PAPER_ROWS} == set(range(1, 10))
    assert sum(r.source is RowSource.PAPER for r in POLICY.values()) == 9
    assert all(ROWS_BY_ID[i].row_id == i for i in range(1, 19))


def test_paper_rows_are_table_1():
    assert len(PAPER_ROWS) == 9
    for r in PAPER_ROWS:
        assert POLICY[r.cell] is r
        assert r.text  # the printed row travels with the data, for the UI


@pytest.mark.parametrize(
    ("field", "value", "band_index", "expected"),
    [
        ("d_cd_px", 10.0, 0, 1),  # exactly λ0 -> middle band
        ("d_cd_px", 9.999, 0, 0),
        ("d_cd_px", 30.0, 0, 2),  # exactly λ1 -> worst band
        ("d_cd_px", 29.99, 0, 1),
        ("d_d_px", 20.0, 1, 1),  # exactly ε0 -> "≥ ε0" (row 6's convention, also used for row 9)
        ("d_d_px", 19.99, 1, 0),
        ("s_hist", 0.2, 2, 1),
        ("s_hist", 0.5, 2, 2),
        ("s_hist", 0.0, 2, 0),
        ("d_cd_px", None, 0, 2),  # unmeasurable -> worst band
        ("d_d_px", None, 1, 1),
        ("s_hist", None, 2, 2),
    ],
)
def test_boundaries_go_to_the_worse_band_and_missing_is_worst(field, value, band_index, expected):
    ev = dataclasses.replace(Evidence(0.0, 0.0, 0.0), **{field: value})
    cell = cell_of(ev, P)
    assert (cell.cd, cell.dd, cell.sh)[band_index] == expected


def test_missing_depth_measurement_is_a_reinitialisation_cell():
    row = row_for(cell_of(Evidence(None, None, None), P))
    assert row.row_id == 9 and row.reinit


@pytest.mark.parametrize(
    ("kwargs", "fields"),
    [
        ({"lambda0_px": 30.0, "lambda1_px": 30.0}, "lambda0_px/lambda1_px"),
        ({"lambda0_px": 40.0, "lambda1_px": 30.0}, "lambda0_px/lambda1_px"),
        ({"delta0": 0.5, "delta1": 0.4}, "delta0/delta1"),
        ({"scale_min": 1.0, "scale_max": 1.0, "delta0": 0.3}, None),
        ({"eps0_px": -1.0}, "eps0_px"),
        ({"reinit_hold_frames": 2.5}, "reinit_hold_frames"),
        ({"scale_from_depth": 1}, "scale_from_depth"),
    ],
)
def test_params_validation_names_the_fields(kwargs, fields):
    if fields is None:
        FeedbackParams(**kwargs)
        return
    with pytest.raises(ValueError, match=fields):
        FeedbackParams(**kwargs)


def test_cell_rejects_out_of_range_bands():
    with pytest.raises(ValueError, match="Cell"):
        Cell(0, 2, 0)


# Every (Mode, Event) pair and the mode it leads to.
EXPECTED_TRANSITIONS = {
    (Mode.TRACKING, Event.NORMAL): Mode.TRACKING,
    (Mode.TRACKING, Event.FAILURE): Mode.LOST,
    (Mode.TRACKING, Event.HOLDING): Mode.TRACKING,
    (Mode.TRACKING, Event.NO_EVIDENCE): Mode.TRACKING,
    (Mode.TRACKING, Event.EVIDENCE): Mode.TRACKING,
    (Mode.TRACKING, Event.CONFIRMED): Mode.TRACKING,
    (Mode.LOST, Event.NORMAL): Mode.LOST,
    (Mode.LOST, Event.FAILURE): Mode.LOST,
    (Mode.LOST, Event.HOLDING): Mode.LOST,
    (Mode.LOST, Event.NO_EVIDENCE): Mode.LOST,
    (Mode.LOST, Event.EVIDENCE): Mode.RECOVERING,
    (Mode.LOST, Event.CONFIRMED): Mode.TRACKING,
    (Mode.RECOVERING, Event.NORMAL): Mode.RECOVERING,
    (Mode.RECOVERING, Event.FAILURE): Mode.RECOVERING,
    (Mode.RECOVERING, Event.HOLDING): Mode.RECOVERING,
    (Mode.RECOVERING, Event.NO_EVIDENCE): Mode.LOST,
    (Mode.RECOVERING, Event.EVIDENCE): Mode.RECOVERING,
    (Mode.RECOVERING, Event.CONFIRMED): Mode.TRACKING,
}


def test_every_mode_event_pair():
    assert len(EXPECTED_TRANSITIONS) == len(Mode) * len(Event)
    for (mode, event), expected in EXPECTED_TRANSITIONS.items():
        assert transition(mode, event) is expected, (mode, event)
    assert all(k in EXPECTED_TRANSITIONS for k in TRANSITIONS)


GOOD = Evidence(2.0, 1.0, 0.05, depth_ratio=1.0)
OCCLUDED = Evidence(60.0, 50.0, 0.9)  # row 9
STILL_OCCLUDED = Evidence(60.0, 5.0, 0.9)  # rule cell, no reinit flag, but we are lost anyway
OCCLUDER_AGREES = Evidence(2.0, 1.0, 0.05, depth_ratio=0.5)  # agreement, but on something nearer


def _run(script, params):
    state = MachineState()
    modes, events = [], []
    for ev in script:
        state, event = next_state(state, row_for(cell_of(ev, params)), ev, params)
        modes.append(state.mode)
        events.append(event)
    return modes, events, state


def test_scripted_occlusion_sequence():
    params = dataclasses.replace(P, reinit_hold_frames=3, recover_confirm_frames=2)
    script = [GOOD, GOOD, OCCLUDED, STILL_OCCLUDED, GOOD, OCCLUDER_AGREES, GOOD, OCCLUDED, GOOD, GOOD, GOOD]
    modes, events, _ = _run(script, params)
    T, L, R = Mode.TRACKING, Mode.LOST, Mode.RECOVERING
    assert events == [
        Event.NORMAL, Event.NORMAL, Event.FAILURE, Event.HOLDING, Event.HOLDING,  # hold: 3 frames incl. failure
        Event.NO_EVIDENCE,  # agreement on a nearer object is not recovery
        Event.EVIDENCE, Event.NO_EVIDENCE,  # back to LOST without restarting the hold
        Event.EVIDENCE, Event.CONFIRMED, Event.NORMAL,
    ]
    assert modes == [T, T, L, L, L, L, R, L, R, T, T]


def test_hold_counts_frames_since_failure_and_is_a_parameter():
    for hold in (1, 5, 10):
        params = dataclasses.replace(P, reinit_hold_frames=hold, recover_confirm_frames=1)
        modes, events, _ = _run([GOOD, OCCLUDED] + [GOOD] * 12, params)
        first_back = modes.index(Mode.TRACKING, 2)
        # failure at frame 1; frames 1..hold are held (hold frames without an update), recovery next.
        assert first_back == 1 + hold, hold
        assert events[first_back] is Event.CONFIRMED


def test_a_pass_at_another_place_starts_the_confirmation_count_again():
    """recover_same_place: two passing frames at places λ1 apart are two candidates, not one confirmed target."""
    params = dataclasses.replace(P, reinit_hold_frames=1, recover_confirm_frames=2)
    elsewhere = dataclasses.replace(GOOD, moved=True)
    modes, events, _ = _run([GOOD, OCCLUDED, GOOD, elsewhere, elsewhere, GOOD], params)
    assert events[2:] == [Event.EVIDENCE, Event.EVIDENCE, Event.EVIDENCE, Event.CONFIRMED]
    assert modes[-1] is Mode.TRACKING and Mode.TRACKING not in modes[2:5]
    modes, events, _ = _run([GOOD, OCCLUDED, GOOD, GOOD], params)  # the same place twice: confirmed
    assert events[3] is Event.CONFIRMED
    assert not registry.get("rgbd").preset("paper").feedback.recover_same_place


def test_failure_confirm_frames_needs_consecutive_reinit_cells():
    params = dataclasses.replace(P, failure_confirm_frames=2)
    modes, events, _ = _run([GOOD, OCCLUDED, GOOD, OCCLUDED, OCCLUDED], params)
    assert modes == [Mode.TRACKING] * 4 + [Mode.LOST]
    assert events[1] is Event.NORMAL and events[4] is Event.FAILURE


def test_recovery_test():
    p = P
    assert recovery_evidence(Evidence(2.0, 0.0, 0.0, depth_ratio=1.1), p)
    assert not recovery_evidence(Evidence(2.0, 0.0, 0.0, depth_ratio=0.6), p)
    assert not recovery_evidence(Evidence(12.0, 0.0, 0.0, depth_ratio=1.0), p)
    assert not recovery_evidence(Evidence(None, None, None), p)
    assert recovery_evidence(Evidence(None, None, None, ct_score_ratio=0.9), p)
    assert not recovery_evidence(Evidence(None, None, None, ct_score_ratio=0.5), p)


def test_a_high_ct_score_away_from_the_targets_depth_is_no_recovery():
    """recover_score_at_depth: the frozen classifier scoring an occluder well is not the target back."""
    scored = Evidence(None, None, None, ct_score_ratio=1.5)
    assert P.recover_score_at_depth
    assert recovery_evidence(dataclasses.replace(scored, score_at_depth=True), P)
    assert not recovery_evidence(dataclasses.replace(scored, score_at_depth=False), P)
    assert recovery_evidence(dataclasses.replace(scored, score_at_depth=False),
                             dataclasses.replace(P, recover_score_at_depth=False))
    assert not registry.get("rgbd").preset("paper").feedback.recover_score_at_depth


def test_recovery_by_depth_histogram_is_a_parameter_off_in_the_paper():
    depth_back = Evidence(80.0, 0.0, 0.0, depth_ratio=0.6, ct_score_ratio=-1.0, depth_match=True)
    assert recovery_evidence(depth_back, P)
    assert not recovery_evidence(dataclasses.replace(depth_back, depth_match=False), P)
    assert not recovery_evidence(dataclasses.replace(depth_back, depth_match=None), P)
    assert not recovery_evidence(depth_back, dataclasses.replace(P, recover_by_depth=False))
    paper = registry.get("rgbd").preset("paper").feedback
    assert not paper.recover_by_depth and not paper.recover_depth_search
    assert paper.reinit_hold_frames == 10


def test_next_mode_matches_next_state():
    for cell in ALL_CELLS:
        ev = Evidence(CD_VALUES[cell.cd], DD_VALUES[cell.dd], SH_VALUES[cell.sh])
        expected = Mode.LOST if POLICY[cell].reinit else Mode.TRACKING
        assert next_mode(Mode.TRACKING, cell, ev, P) is expected
    assert next_mode(Mode.LOST, Cell(0, 0, 0), GOOD, P, frames_since_failure=P.reinit_hold_frames - 2) is Mode.LOST
    assert next_mode(Mode.LOST, Cell(0, 0, 0), GOOD, P, frames_since_failure=P.reinit_hold_frames) is Mode.RECOVERING


def test_actions():
    row2 = POLICY[Cell(1, 0, 0)]
    a = actions_for(row2, Mode.TRACKING, Event.NORMAL, P)
    assert a.radius_factor == 1.2 and a.alpha_factor == P.alpha_factor and a.beta_factor == P.beta_factor
    assert a.update_classifier and a.report_target and not a.reset_vrv
    a4 = actions_for(POLICY[Cell(0, 1, 0)], Mode.TRACKING, Event.NORMAL, P)
    assert a4.reset_vrv and a4.alpha_factor == 1.0 and a4.radius_factor == 1.2
    a8 = actions_for(POLICY[Cell(0, 0, 2)], Mode.TRACKING, Event.NORMAL, P)
    assert not a8.update_classifier and a8.radius_factor == 1.5
    for mode in (Mode.LOST, Mode.RECOVERING):
        lost = actions_for(POLICY[Cell(0, 0, 0)], mode, Event.EVIDENCE, P)
        assert not lost.update_classifier and not lost.report_target
        assert lost.radius_factor == P.lost_radius_factor and lost.alpha_factor == P.lost_alpha_factor
    back = actions_for(POLICY[Cell(0, 0, 0)], Mode.TRACKING, Event.CONFIRMED, P)
    assert back.reinitialise and back.report_target and not back.update_classifier
    pending = actions_for(POLICY[Cell(2, 1, 2)], Mode.TRACKING, Event.NORMAL, P)
    assert pending.report_target and not pending.update_classifier


def test_score_failure_is_a_failure_only_when_enabled():
    row1 = POLICY[Cell(0, 0, 0)]
    collapsed = Evidence(2.0, 1.0, 0.05, ct_score_ratio=-0.5)
    fine = Evidence(2.0, 1.0, 0.05, ct_score_ratio=0.9)
    on = dataclasses.replace(P, score_failure=True, lost_score_ratio=0.0)
    off = dataclasses.replace(P, score_failure=False)
    assert classify_event(MachineState(), row1, collapsed, on) is Event.FAILURE
    assert classify_event(MachineState(), row1, fine, on) is Event.NORMAL
    assert classify_event(MachineState(), row1, collapsed, off) is Event.NORMAL
    # Unknown ratio (no positive reference yet) never fails.
    assert classify_event(MachineState(), row1, Evidence(2.0, 1.0, 0.05), on) is Event.NORMAL


def test_holding_matches_the_events_of_the_reinit_hold():
    # rgbd skips its recovery searches exactly on the frames the machine answers HOLDING.
    params = dataclasses.replace(P, reinit_hold_frames=4)
    assert not holding(MachineState(), params)
    row = row_for(Cell(0, 0, 0))
    agree = Evidence(d_cd_px=1.0, d_d_px=1.0, s_hist=0.0, depth_ratio=1.0)
    for since in range(6):
        for mode in (Mode.LOST, Mode.RECOVERING):
            state = MachineState(mode, since)
            assert holding(state, params) == (classify_event(state, row, agree, params) is Event.HOLDING)
            assert holding(state, params) == (since < 3)


# --- decide: each Table 1 row on its own, from hand-made measures (P's bands) -----------------------

TRACKING = MachineState()


def _actions(radius: float, *, kalman: bool = False, reset_vrv: bool = False, update: bool) -> Actions:
    return Actions(radius_factor=radius, candidates_factor=1.0,
                   alpha_factor=P.alpha_factor if kalman else 1.0, beta_factor=P.beta_factor if kalman else 1.0,
                   update_classifier=update, reset_vrv=reset_vrv, reinitialise=False, report_target=True)


@pytest.mark.parametrize(("row_id", "d_cd", "d_d", "s_hist", "actions"), [
    (1, 4.0, 3.0, 0.05, _actions(1.0, update=True)),
    (2, 18.0, 3.0, 0.05, _actions(1.2, kalman=True, update=True)),
    (3, 55.0, 3.0, 0.05, _actions(1.5, update=False)),
    (4, 4.0, 40.0, 0.05, _actions(1.2, reset_vrv=True, update=True)),
    (5, 18.0, 40.0, 0.05, _actions(1.5, kalman=True, reset_vrv=True, update=True)),
    (7, 4.0, 3.0, 0.3, _actions(1.2, update=True)),
    (8, 4.0, 3.0, 0.8, _actions(1.5, update=False)),
])
def test_decide_each_tracking_row(row_id, d_cd, d_d, s_hist, actions):
    d = decide(TRACKING, Evidence(d_cd, d_d, s_hist), P)
    assert d.row.row_id == row_id and d.row.source is RowSource.PAPER
    assert d.event is Event.NORMAL and d.state == TRACKING
    assert d.actions == actions


@pytest.mark.parametrize(("row_id", "d_cd", "d_d", "s_hist"), [(6, 55.0, 40.0, 0.05), (9, 55.0, 40.0, 0.8)])
def test_decide_each_reinitialisation_row_loses_the_target(row_id, d_cd, d_d, s_hist):
    d = decide(TRACKING, Evidence(d_cd, d_d, s_hist), P)
    assert d.row.row_id == row_id and d.event is Event.FAILURE
    assert d.state == MachineState(Mode.LOST, 0, 0, 0)
    assert d.actions == Actions(radius_factor=P.lost_radius_factor, candidates_factor=P.lost_candidates_factor,
                                alpha_factor=P.lost_alpha_factor, beta_factor=1.0, update_classifier=False,
                                reset_vrv=False, reinitialise=False, report_target=False)


def test_decide_a_reinitialisation_row_not_yet_confirmed_keeps_reporting_without_update():
    params = dataclasses.replace(P, failure_confirm_frames=2)
    d = decide(TRACKING, Evidence(55.0, 40.0, 0.05), params)
    assert d.row.row_id == 6 and d.event is Event.NORMAL and d.state.failure_streak == 1
    assert d.actions.report_target and not d.actions.update_classifier
    assert d.actions.radius_factor == params.lost_radius_factor


def test_decide_confirmed_recovery_reinitialises():
    params = dataclasses.replace(P, recover_confirm_frames=1, reinit_hold_frames=0)
    lost = MachineState(Mode.LOST, frames_since_failure=5)
    d = decide(lost, Evidence(4.0, 3.0, 0.05, depth_ratio=1.0), params)
    assert d.event is Event.CONFIRMED and d.state.mode is Mode.TRACKING
    assert d.actions.reinitialise and d.actions.report_target and not d.actions.update_classifier


def test_named_rows_are_their_cells():
    assert ROW_STEADY.cell == Cell(0, 0, 0) and ROW_STEADY.row_id == 1
    assert ROW_CT_AWAY.cell == Cell(2, 0, 0) and ROW_CT_AWAY.row_id == 3


# --- the measures declared once ------------------------------------------------------------------

def test_measures_are_the_cell_fields_and_their_bounds_are_band_params():
    assert tuple(m.key for m in MEASURES) == tuple(f.name for f in dataclasses.fields(Cell))
    assert BAND_PARAMS == ("lambda0_px", "lambda1_px", "eps0_px", "delta0", "delta1")
    assert [m.symbols() for m in MEASURES] == [("λ0", "λ1"), ("ε0",), ("δ0", "δ1")]
    assert MEASURES[0].band_labels() == ("d_CD < λ0", "λ0 ≤ d_CD < λ1", "d_CD ≥ λ1")
    assert MEASURES[1].thresholds(P) == (20.0,)
    for m in MEASURES:
        ev = Evidence(**{n.field: None for n in MEASURES})
        assert m.band(m.value(ev), P) == m.n_bands - 1  # not measured: worst band


def test_decision_inputs_see_lambda0_only_while_lost():
    ev = Evidence(12.0, 3.0, 0.05)  # band 1 for λ0 = 10 and for λ0 = 15
    wider = dataclasses.replace(P, lambda0_px=15.0)
    assert decision_inputs(ev, False, P) == (Cell(1, 0, 0), None)
    assert decision_inputs(ev, False, wider) == (Cell(0, 0, 0), None)
    assert decision_inputs(ev, True, P)[1] is False and decision_inputs(ev, True, wider)[1] is True
