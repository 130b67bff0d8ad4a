"""The paper's feedback strategy (Pan, Shi, Guo 2015, Section 3.3, Table 1) as data, plus its state machine.

Pure logic: no images, no trackers. ``tracker.rgbd`` measures, this module decides (:func:`decide`).
The parameters are declared in :mod:`tracker.feedback_params` and re-exported here.

Measures, per frame n+1 (all in pixels except ``s_hist``):

* d_CD = |I_C(n+1) − I_D(n+1)| — distance between the colour (CT) and depth (VR-V) tracker centres.
* d_D  = |I_D(n+1) − I_D(n)|   — how far the depth tracker moved since the previous frame.
* s_hist — Bhattacharyya *distance* between the target's depth histograms of frames n and n+1
  (``cv2.compareHist(..., HISTCMP_BHATTACHARYYA)``: 0 = identical, 1 = disjoint). The paper says
  "similarity measured with Bhattacharyya coefficient" but its table treats ``s_hist < δ0`` as the good
  case, which only makes sense for a distance, so a distance it is. ``tracker.rgbd`` computes the
  histograms on raw metres (see ``tracker.rgbd.target_depth_hist`` for why not VR-V's equalised grey);
  ``HistReference.MODEL`` compares with a running model instead of frame n.

Bands and the boundary convention. Each measure is cut into half-open intervals ``[lo, hi)``: a value
exactly on a boundary belongs to the *upper* (worse) band::

    d_CD:   band 0 = [0, λ0),  band 1 = [λ0, λ1),  band 2 = [λ1, ∞)
    d_D:    band 0 = [0, ε0),  band 1 = [ε0, ∞)
    s_hist: band 0 = [0, δ0),  band 1 = [δ0, δ1),  band 2 = [δ1, ∞)

The paper mixes ``>`` and ``≥`` (row 6 says d_D ≥ ε0, row 9 says d_D > ε0, rows 2/5 leave d_CD = λ0
uncovered); the half-open rule is row 6's and row 4's convention applied everywhere, and it is the
conservative choice: ties go to the band that trusts the trackers less. A measure that cannot be
computed (the depth tracker has no measurement, so no position or no histogram) is put in its worst
band — no evidence that the trackers agree is treated as evidence that they do not.

The table. ``PAPER_ROWS`` holds Table 1's nine rows verbatim. The paper covers 9 of the 3×2×3 = 18
cells; :data:`POLICY` makes it total by the **dominance rule**: a cell the paper leaves open takes the
most conservative combination of every paper row it *dominates*, i.e. every row whose band is ≤ the
cell's band on all three measures (every warning that row reacts to is present in the cell, at least
as strongly). Combination: the largest radius factor; the Kalman noise is adjusted, VR-V is reset and
the trackers are re-initialised if *any* of those rows says so; the classifier updates only if *all* of
them say so. Row 1 (all good) is dominated by every cell, so each filled cell has at least one source.
Filled cells get ids 10–18 and ``source = RowSource.RULE``.

The state machine (:class:`Mode`, :class:`Event`, :data:`TRANSITIONS`). Rows 6 and 9 ("Reinitialization":
"classifier updating will terminate for 10 frames and then attempt to reinitialise the valid tracking
process after recovery of the target") become::

    TRACKING --FAILURE--> LOST --(hold served)--EVIDENCE--> RECOVERING --CONFIRMED--> TRACKING
                           ^                                     |
                           +-------------NO_EVIDENCE-------------+

FAILURE is a reinitialisation cell (rows 6, 9 and the filled cell 14) or — beyond the paper, with
``score_failure`` — CT's best score below ``lost_score_ratio`` × its reference score (0 by default: the
best candidate looks more like background than target). A full occlusion that VR-V follows smoothly
keeps d_D small and never reaches rows 6/9, but it does collapse CT's score.
``failure_confirm_frames`` consecutive failure frames are required (1 = the paper).

While LOST or RECOVERING the target is reported absent (beyond the paper: for ``coast_frames`` after
the failure the last box while the target's depth is still in it, and the tentative box while
RECOVERING, see :class:`Report`), the classifier never updates and CT searches a wider region. The hold counts frames since the failure, so dropping back from RECOVERING to LOST does
not restart it. **Recovery test** (one frame's evidence, see :func:`recovery_evidence`): either

* the trackers agree again — d_CD < λ0 with a depth measurement — and the depth tracker's target depth
  is within ``recover_depth_tol`` of the depth the target had when it was lost (an occluder in front
  of the target agrees with nothing: it is nearer), or
* CT's frozen classifier scores its best candidate at least ``recover_score_ratio`` × the score it gave
  the target while tracking well (the classifier did not learn the occluder, so a high score means the
  target's appearance is back).
* beyond the paper (``recover_by_depth``): the depth profile at CT's detection, at VR-V's position or
  at the densest target-depth box is within ``recover_hist_max`` of the model of steady pre-loss
  frames — the target's depth profile is back there, whatever the frozen classifier scores and
  wherever the other tracker is.

``recover_confirm_frames`` consecutive passing frames confirm the recovery; then ``tracker.rgbd``
re-learns CT and resets VR-V at the agreed position.
"""

from __future__ import annotations

import dataclasses
import enum
import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import cast

from tracker.feedback_params import FeedbackParams as FeedbackParams
from tracker.feedback_params import HistReference as HistReference

# --------------------------------------------------------------------------------------------------
# The measures, their bands and cells


@dataclass(frozen=True)
class Evidence:
    """One frame's measures. ``None`` = could not be measured (no depth measurement / histogram)."""

    d_cd_px: float | None
    d_d_px: float | None
    s_hist: float | None
    depth_ratio: float | None = None
    """VR-V's target depth now / the target depth when it was lost (recovery test only)."""
    ct_score_ratio: float | None = None
    """CT's best score / the reference score while tracking well (recovery test only)."""
    depth_match: bool | None = None
    """A candidate position's depth histogram matches the pre-loss one (``recover_by_depth`` only)."""
    surface_lost: bool = False
    """VR-V left the target's depth and CT's box does not hold it either (``vrv_surface_check``)."""
    score_at_depth: bool | None = None
    """CT's best candidate box holds the target's depth (``recover_score_at_depth``, recovery test only)."""
    moved: bool = False
    """The recovery test's place is λ1 or more from the previous frame's (``recover_same_place``): a new candidate."""


def _band(value: float | None, bounds: tuple[float, ...]) -> int:
    # Half-open [lo, hi): a value on a boundary goes up. Missing value: worst band.
    if value is None:
        return len(bounds)
    return sum(1 for b in bounds if value >= b)


@dataclass(frozen=True)
class Measure:
    """One of Table 1's measures, declared once: the band logic, the records, the tuning view, the
    plots, the rerun export and the incremental re-run all read it from :data:`MEASURES`."""

    key: str
    """The :class:`Cell` field holding its band."""
    field: str
    """The :class:`Evidence` and :class:`FeedbackRecord` field holding its value."""
    name: str
    """As the paper writes it."""
    unit: str
    bounds: tuple[str, ...]
    """The :class:`FeedbackParams` fields of its band boundaries, ascending."""

    @property
    def n_bands(self) -> int:
        return len(self.bounds) + 1

    def symbols(self) -> tuple[str, ...]:
        """The boundaries' symbols (λ0, λ1), from their parameter declarations."""
        meta = {f.name: f.metadata for f in dataclasses.fields(FeedbackParams)}
        return tuple(meta[b]["symbol"] or b for b in self.bounds)

    def thresholds(self, params: FeedbackParams) -> tuple[float, ...]:
        return tuple(float(getattr(params, b)) for b in self.bounds)

    def value(self, measures: Evidence | FeedbackRecord) -> float | None:
        """This measure's value on an :class:`Evidence` or a :class:`FeedbackRecord`."""
        # getattr types as Any: ``field`` names a ``float | None`` field that both classes declare.
        return cast("float | None", getattr(measures, self.field))

    def band(self, value: float | None, params: FeedbackParams) -> int:
        """The band ``value`` lands in (module docstring: half-open, ties and no value go up)."""
        return _band(value, self.thresholds(params))

    def band_labels(self) -> tuple[str, ...]:
        """One label per band: ``d_CD < λ0``, ``λ0 ≤ d_CD < λ1``, ``d_CD ≥ λ1``."""
        sym = self.symbols()
        inner = [f"{a} ≤ {self.name} < {b}" for a, b in zip(sym, sym[1:])]
        return (f"{self.name} < {sym[0]}", *inner, f"{self.name} ≥ {sym[-1]}")


MEASURES: tuple[Measure, ...] = (
    Measure("cd", "d_cd_px", "d_CD", "px", ("lambda0_px", "lambda1_px")),
    Measure("dd", "d_d_px", "d_D", "px", ("eps0_px",)),
    Measure("sh", "s_hist", "s_hist", "", ("delta0", "delta1")),
)
"""Table 1's measures in the order of :class:`Cell`'s fields."""

BAND_PARAMS: tuple[str, ...] = tuple(b for m in MEASURES for b in m.bounds)
"""Every :class:`FeedbackParams` field that is a band boundary."""

DECISION_PARAMS: tuple[str, ...] = BAND_PARAMS
"""The fields that act on a run only through the per-frame decision (:func:`decision_inputs`): the
band boundaries; λ0 is also the recovery test's agreement bound."""


@dataclass(frozen=True)
class Cell:
    """Band indices of (d_CD, d_D, s_hist): 0..2, 0..1, 0..2."""

    cd: int
    dd: int
    sh: int

    def __post_init__(self) -> None:
        if not all(0 <= getattr(self, m.key) < m.n_bands for m in MEASURES):
            expected = ", ".join(f"{m.key} in 0..{m.n_bands - 1}" for m in MEASURES)
            raise ValueError(f"Cell: expected {expected}, got {self}")

    def dominates(self, other: Cell) -> bool:
        """True when this cell is at least as bad as ``other`` on every measure."""
        return all(getattr(self, m.key) >= getattr(other, m.key) for m in MEASURES)


ALL_CELLS: tuple[Cell, ...] = tuple(
    Cell(c, d, s) for s, d, c in itertools.product(*(range(m.n_bands) for m in reversed(MEASURES)))
)


def cell_of(evidence: Evidence, params: FeedbackParams) -> Cell:
    """The table cell one frame's measures land in (see the module docstring for the convention)."""
    return Cell(**{m.key: m.band(m.value(evidence), params) for m in MEASURES})


def trackers_agree(d_cd_px: float | None, params: FeedbackParams) -> bool:
    """The recovery test's agreement half: d_CD measured and below λ0."""
    return d_cd_px is not None and d_cd_px < params.lambda0_px


def decision_inputs(evidence: Evidence, lost: bool, params: FeedbackParams) -> tuple[Cell, bool | None]:
    """What the :data:`DECISION_PARAMS` decide on one frame: its cell and, while lost, whether the
    trackers agree. Two parameter sets giving the same value here decide that frame alike."""
    return cell_of(evidence, params), trackers_agree(evidence.d_cd_px, params) if lost else None


# --------------------------------------------------------------------------------------------------
# Table 1


class RowSource(enum.Enum):
    PAPER = "paper"
    RULE = "rule"


@dataclass(frozen=True)
class TableRow:
    """One row of the policy: the cell it covers and what to do there.

    ``radius_factor`` is γ/γ0; ``None`` in the reinitialisation rows, where the paper gives no radius
    (the lost mode's ``lost_radius_factor`` applies). ``adjust_kalman`` is the table's "α_CT, β_CT".
    """

    row_id: int
    cell: Cell
    radius_factor: float | None
    adjust_kalman: bool
    reset_vrv: bool
    reinit: bool
    update_classifier: bool
    source: RowSource
    text: str


def _paper(row_id: int, cd: int, dd: int, sh: int, radius: float | None, adjust: bool, reset: bool,
           reinit: bool, update: bool, text: str) -> TableRow:
    return TableRow(row_id, Cell(cd, dd, sh), radius, adjust, reset, reinit, update, RowSource.PAPER, text)


# Table 1, verbatim: (No., d_CD band, d_D band, s_hist band, γ/γ0, α_CT β_CT, Reset VR-V, Reinitialization,
# Classifier Update, the row as printed).
PAPER_ROWS: tuple[TableRow, ...] = (
    _paper(1, 0, 0, 0, 1.0, False, False, False, True,
           "d_CD < λ0, d_D < ε0, s_hist < δ0: γ = γ0; update"),
    _paper(2, 1, 0, 0, 1.2, True, False, False, True,
           "λ0 < d_CD < λ1, d_D < ε0, s_hist < δ0: α_CT, β_CT, γ = 1.2γ0; update"),
    _paper(3, 2, 0, 0, 1.5, False, False, False, False,
           "d_CD > λ1, d_D < ε0, s_hist < δ0: γ = 1.5γ0; no update"),
    _paper(4, 0, 1, 0, 1.2, False, True, False, True,
           "d_CD < λ0, d_D ≥ ε0, s_hist < δ0: γ = 1.2γ0, Reset VR-V; update"),
    _paper(5, 1, 1, 0, 1.5, True, True, False, True,
           "λ0 < d_CD < λ1, d_D ≥ ε0, s_hist < δ0: α_CT, β_CT, γ = 1.5γ0, Reset VR-V; update"),
    _paper(6, 2, 1, 0, None, False, False, True, False,
           "d_CD > λ1, d_D ≥ ε0, s_hist < δ0: Reinitialization; no update"),
    _paper(7, 0, 0, 1, 1.2, False, False, False, True,
           "d_CD < λ0, d_D < ε0, δ0 < s_hist < δ1: γ = 1.2γ0; update"),
    _paper(8, 0, 0, 2, 1.5, False, False, False, False,
           "d_CD < λ0, d_D < ε0, s_hist > δ1: γ = 1.5γ0; no update"),
    _paper(9, 2, 1, 2, None, False, False, True, False,
           "d_CD > λ1, d_D > ε0, s_hist > δ1: Reinitialization; no update"),
)


def _fill_by_rule(cell: Cell, row_id: int, rows: tuple[TableRow, ...]) -> TableRow:
    sources = [r for r in rows if cell.dominates(r.cell)]
    radii = [r.radius_factor for r in sources if r.radius_factor is not None]
    reinit = any(r.reinit for r in sources)
    ids = ",".join(str(r.row_id) for r in sources)
    return TableRow(
        row_id=row_id,
        cell=cell,
        radius_factor=None if reinit else max(radii),
        adjust_kalman=any(r.adjust_kalman for r in sources),
        reset_vrv=any(r.reset_vrv for r in sources),
        reinit=reinit,
        update_classifier=all(r.update_classifier for r in sources),
        source=RowSource.RULE,
        text=f"filled by rule: most conservative of dominated paper rows {ids}",
    )


def _build_policy(rows: tuple[TableRow, ...]) -> dict[Cell, TableRow]:
    by_cell = {r.cell: r for r in rows}
    if len(by_cell) != len(rows):
        raise ValueError("PAPER_ROWS: two rows cover the same cell")
    policy: dict[Cell, TableRow] = {}
    next_id = len(rows) + 1
    for cell in ALL_CELLS:
        if cell in by_cell:
            policy[cell] = by_cell[cell]
        else:
            policy[cell] = _fill_by_rule(cell, next_id, rows)
            next_id += 1
    return policy


POLICY: Mapping[Cell, TableRow] = _build_policy(PAPER_ROWS)
"""All 18 cells → the row that fires there (paper rows 1–9, filled-by-rule rows 10–18)."""

ROWS_BY_ID: Mapping[int, TableRow] = {r.row_id: r for r in POLICY.values()}


def row_for(cell: Cell) -> TableRow:
    return POLICY[cell]


ROW_STEADY: TableRow = ROWS_BY_ID[1]
"""Row 1: every measure in its good band. The CT reference score is refined on it."""
ROW_CT_AWAY: TableRow = ROWS_BY_ID[3]
"""Row 3: CT ≥ λ1 from a steady VR-V on a steady depth histogram (``ct_reset_frames`` counts it)."""


# --------------------------------------------------------------------------------------------------
# State machine


class Mode(enum.Enum):
    TRACKING = "tracking"
    """Table 1 drives CT; the target is reported."""
    LOST = "lost"
    """After rows 6/9: no classifier update, wide search, target reported absent, waiting out the hold."""
    RECOVERING = "recovering"
    """Hold served and the recovery test passed at least once; still absent until confirmed."""


class Report(enum.Enum):
    """What the frame's result box is."""

    TARGET = "target"
    """Tracking: the tracker's box."""
    LAST_SEEN = "last_seen"
    """Just lost, the target still partly in its last box (``coast_frames``): that box."""
    TENTATIVE = "tentative"
    """Recovering, not yet confirmed (``report_recovering``): the box where the evidence is."""
    ABSENT = "absent"
    """Lost: no box."""


class Event(enum.Enum):
    NORMAL = "normal"
    """A non-reinitialisation cell fired (or a reinit cell not yet confirmed)."""
    FAILURE = "failure"
    """A reinitialisation cell fired ``failure_confirm_frames`` times in a row."""
    HOLDING = "holding"
    """Lost, and the reinit hold is not served yet."""
    NO_EVIDENCE = "no_evidence"
    """Recovery test failed this frame."""
    EVIDENCE = "evidence"
    """Recovery test passed, not yet for ``recover_confirm_frames`` frames in a row."""
    CONFIRMED = "confirmed"
    """Recovery test passed for ``recover_confirm_frames`` frames in a row: re-initialise."""


# Explicit transitions; any pair not listed keeps the mode (classify_event never produces those pairs,
# the self-transition keeps the machine total).
TRANSITIONS: Mapping[tuple[Mode, Event], Mode] = {
    (Mode.TRACKING, Event.FAILURE): Mode.LOST,
    (Mode.LOST, Event.EVIDENCE): Mode.RECOVERING,
    (Mode.LOST, Event.CONFIRMED): Mode.TRACKING,
    (Mode.RECOVERING, Event.CONFIRMED): Mode.TRACKING,
    (Mode.RECOVERING, Event.NO_EVIDENCE): Mode.LOST,
}


def transition(mode: Mode, event: Event) -> Mode:
    return TRANSITIONS.get((mode, event), mode)


@dataclass(frozen=True)
class MachineState:
    """The feedback state carried between frames."""

    mode: Mode = Mode.TRACKING
    frames_since_failure: int = 0
    """Frames since the failure that entered LOST (0 while tracking)."""
    failure_streak: int = 0
    """Consecutive reinit cells while tracking."""
    recovery_streak: int = 0
    """Consecutive frames passing the recovery test while lost/recovering."""


def recovery_evidence(evidence: Evidence, params: FeedbackParams) -> bool:
    """The recovery test of one frame (module docstring): trackers agree at the old depth, or CT's score is back."""
    agree = trackers_agree(evidence.d_cd_px, params)
    depth_ok = evidence.depth_ratio is None or abs(evidence.depth_ratio - 1.0) < params.recover_depth_tol
    score_back = evidence.ct_score_ratio is not None and evidence.ct_score_ratio >= params.recover_score_ratio
    # A high score on a surface nearer or farther than the target (an occluder the classifier never
    # learnt, but which happens to score well) is no recovery: the appearance must be at the target's depth.
    score_back = score_back and not (params.recover_score_at_depth and evidence.score_at_depth is False)
    depth_back = params.recover_by_depth and bool(evidence.depth_match)
    return (agree and depth_ok) or score_back or depth_back


def is_failure_cell(row: TableRow, evidence: Evidence, params: FeedbackParams) -> bool:
    """Rows 6/9 (Reinitialization); or, whatever the row, the target's surface is lost
    (``vrv_surface_check``) or — with ``score_failure`` — CT's score collapsed."""
    if row.reinit or evidence.surface_lost:
        return True
    return (
        params.score_failure
        and evidence.ct_score_ratio is not None
        and evidence.ct_score_ratio < params.lost_score_ratio
    )


def holding(state: MachineState, params: FeedbackParams) -> bool:
    """The next frame falls inside the reinit hold: no recovery test is taken on it."""
    return state.mode is not Mode.TRACKING and state.frames_since_failure + 1 < params.reinit_hold_frames


def classify_event(state: MachineState, row: TableRow, evidence: Evidence, params: FeedbackParams) -> Event:
    """The event this frame's row and evidence amount to in the current mode."""
    if state.mode is Mode.TRACKING:
        if is_failure_cell(row, evidence, params) and state.failure_streak + 1 >= params.failure_confirm_frames:
            return Event.FAILURE
        return Event.NORMAL
    if state.mode is Mode.LOST or state.mode is Mode.RECOVERING:
        if holding(state, params):
            return Event.HOLDING
        if not recovery_evidence(evidence, params):
            return Event.NO_EVIDENCE
        if _recovery_streak(state, evidence) >= params.recover_confirm_frames:
            return Event.CONFIRMED
        return Event.EVIDENCE
    raise AssertionError(f"unhandled mode {state.mode}")


def _recovery_streak(state: MachineState, evidence: Evidence) -> int:
    """Consecutive passing frames including this one; a pass at another place (``moved``) starts a new count."""
    return 1 if evidence.moved else state.recovery_streak + 1


def next_state(
    state: MachineState, row: TableRow, evidence: Evidence, params: FeedbackParams
) -> tuple[MachineState, Event]:
    """Advance the machine by one frame. Pure."""
    event = classify_event(state, row, evidence, params)
    mode = transition(state.mode, event)
    if mode is Mode.TRACKING:
        failing = state.mode is Mode.TRACKING and is_failure_cell(row, evidence, params)
        streak = state.failure_streak + 1 if failing else 0
        return MachineState(Mode.TRACKING, 0, streak, 0), event
    since = state.frames_since_failure + 1 if state.mode is not Mode.TRACKING else 0
    recovery = _recovery_streak(state, evidence) if event in (Event.EVIDENCE, Event.CONFIRMED) else 0
    return MachineState(mode, since, 0, recovery), event


def next_mode(mode: Mode, cell: Cell, evidence: Evidence, params: FeedbackParams,
              *, frames_since_failure: int = 0, failure_streak: int = 0, recovery_streak: int = 0) -> Mode:
    """The mode after one frame, from the mode, the cell that fired and the evidence."""
    state = MachineState(mode, frames_since_failure, failure_streak, recovery_streak)
    return next_state(state, row_for(cell), evidence, params)[0].mode


# --------------------------------------------------------------------------------------------------
# Actions


@dataclass(frozen=True)
class Actions:
    """What the composed tracker does with CT and VR-V after this frame's decision."""

    radius_factor: float
    """γ/γ0 for the next frame's CT search."""
    candidates_factor: float
    """Candidate count / the normal count for the next frame."""
    alpha_factor: float
    """Kalman measurement-noise multiplier (×α) for the next frame."""
    beta_factor: float
    """Kalman process-noise multiplier (×β) for the next frame."""
    update_classifier: bool
    reset_vrv: bool
    """Reset VR-V to I_C(n+1) (rows 4, 5)."""
    reinitialise: bool
    """Re-learn CT and reset VR-V at the recovered position (the CONFIRMED event)."""
    report_target: bool
    """False while lost/recovering: the frame's result is ``box_xywh=None``."""


def actions_for(row: TableRow, mode: Mode, event: Event, params: FeedbackParams) -> Actions:
    """The actions of the row that fired, overridden by the lost behaviour outside TRACKING.

    Called with the mode *after* the transition: the frame that fails is already handled as lost
    (no update on the frame the occlusion was detected), the frame that confirms recovery re-initialises.
    """
    if mode is Mode.TRACKING:
        if event is Event.CONFIRMED:
            return Actions(radius_factor=1.0, candidates_factor=1.0, alpha_factor=1.0, beta_factor=1.0,
                           update_classifier=False, reset_vrv=False, reinitialise=True, report_target=True)
        if row.reinit:
            # A reinit cell not yet confirmed as a failure: behave like the worst non-reinit row, with
            # the lost-mode radius and no update, but keep reporting.
            return Actions(radius_factor=params.lost_radius_factor, candidates_factor=params.lost_candidates_factor,
                           alpha_factor=1.0, beta_factor=1.0,
                           update_classifier=False, reset_vrv=False, reinitialise=False, report_target=True)
        adjust = row.adjust_kalman
        assert row.radius_factor is not None
        return Actions(
            radius_factor=row.radius_factor,
            candidates_factor=1.0,
            alpha_factor=params.alpha_factor if adjust else 1.0,
            beta_factor=params.beta_factor if adjust else 1.0,
            update_classifier=row.update_classifier,
            reset_vrv=row.reset_vrv,
            reinitialise=False,
            report_target=True,
        )
    if mode is Mode.LOST or mode is Mode.RECOVERING:
        return Actions(radius_factor=params.lost_radius_factor, candidates_factor=params.lost_candidates_factor,
                       alpha_factor=params.lost_alpha_factor, beta_factor=1.0,
                       update_classifier=False, reset_vrv=False, reinitialise=False, report_target=False)
    raise AssertionError(f"unhandled mode {mode}")


@dataclass(frozen=True)
class Decision:
    """Table 1's answer for one frame: the cell the measures land in, the row there, the state
    machine's move and the actions the composed tracker carries out."""

    cell: Cell
    row: TableRow
    state: MachineState
    """The machine after this frame."""
    event: Event
    actions: Actions


def decide(state: MachineState, evidence: Evidence, params: FeedbackParams) -> Decision:
    """One frame's decision from the machine's state and the frame's measures. Pure."""
    cell = cell_of(evidence, params)
    row = row_for(cell)
    after, event = next_state(state, row, evidence, params)
    return Decision(cell=cell, row=row, state=after, event=event, actions=actions_for(row, after.mode, event, params))


# --------------------------------------------------------------------------------------------------
# The per-frame record


@dataclass(frozen=True)
class FeedbackRecord:
    """Everything the feedback decided on one frame; plain values so ``dataclasses.asdict`` serialises it.

    Positions are box centres in pixels; ``None`` where a tracker had no estimate.
    """

    ct_measured_xy: tuple[float, float]
    """CT's best candidate centre, I_C(n+1) before the Kalman correction."""
    ct_xy: tuple[float, float]
    """CT's Kalman-corrected centre (the colour result)."""
    vrv_xy: tuple[float, float] | None
    """VR-V's centre I_D(n+1), None without a depth measurement."""
    vrv_prev_xy: tuple[float, float] | None
    d_cd_px: float | None
    d_d_px: float | None
    s_hist: float | None
    target_depth_m: float | None
    depth_ratio: float | None
    """VR-V's target depth / the depth when the target was lost (the recovery test's depth check)."""
    ct_best_score: float
    ct_score_ratio: float | None
    """CT's best score / its reference score while tracking well."""
    cell: tuple[int, int, int]
    """(d_CD band, d_D band, s_hist band)."""
    row_id: int
    """1–9: Table 1's row; 10–18: filled by rule."""
    row_source: RowSource
    prev_row_id: int | None
    mode: Mode
    prev_mode: Mode
    event: Event
    radius_px: float
    """Sampling radius CT used on this frame."""
    alpha: float
    beta: float
    n_candidates: int
    classifier_updated: bool
    vrv_reset: bool
    ct_reset: bool
    """CT re-learnt at VR-V's position after ``ct_reset_frames`` row-3 frames (beyond the paper)."""
    reinitialised: bool
    next_radius_px: float
    """Radius the actions set for the next frame."""
    box_wh: tuple[float, float]
    scale: float
    """Box size / the initial box size."""
    frames_since_failure: int
    report: Report = Report.TARGET
    """What the frame's result box is (absent, the tracker's, the last-seen or a tentative one)."""
    vrv_rejected_xy: tuple[float, float] | None = None
    """VR-V's own centre when the surface check rejected it (``vrv_surface_check``): ``vrv_xy`` is then
    I_C(n+1), where VR-V was reset before the measures were taken."""
