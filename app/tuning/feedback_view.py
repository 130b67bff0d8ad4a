"""What the tuning view shows about the feedback state machine, computed from a run's records.

Pure functions of ``FrameRecord``s whose ``detail`` is ``tracker.feedback.FeedbackRecord``; no
viser here, so all of it is unit-tested without a browser:

* :class:`FeedbackSeries` — the per-frame measures, fired row and actions as numpy arrays.
* :func:`transitions` — where the fired row (or the mode) changed, and which threshold was crossed.
* :func:`table1_html` — the 18-cell table with the current frame's cell highlighted.
* :func:`actions_html` — the actions taken on one frame.
* :func:`timeline_image` — a strip over the whole sequence: fired row per frame, colour-coded,
  with GT IoU and "absent" overlaid; :func:`frame_at` maps a click on it back to a frame.
* :func:`threshold_lines` — each measure's band boundaries as constant series for the plots, so a
  slider moves its line before the re-run has finished.

The measures, their symbols and their boundary parameters come from ``tracker.feedback.MEASURES``
(read when called, so this module names none of them).
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from collections.abc import Sequence as Seq
from dataclasses import dataclass

import cv2
import numpy as np

from app.web import render
from tracker import feedback as fbk
from tracker.feedback import ALL_CELLS, POLICY, Cell, FeedbackParams, FeedbackRecord, Mode, Report, RowSource, TableRow
from tracker.types import FrameRecord

# ---------------------------------------------------------------------------------------------------
# Colours: by what a row *does*, so the strip reads as a severity scale (green = trusting both
# trackers, red = re-initialisation). Rule-filled rows share their severity colour and are drawn
# darker, as the table marks them.

_SEVERITY_BGR = (
    (90, 170, 60),  # 0: γ0, update — all is well
    (60, 200, 230),  # 1: 1.2γ0 or adjusted Kalman, still updating
    (40, 140, 245),  # 2: 1.5γ0 or VR-V reset
    (40, 90, 230),  # 3: no classifier update
    (60, 40, 200),  # 4: re-initialisation
)
_LOST_BGR = (150, 90, 130)  # mode LOST / RECOVERING: target reported absent
_NO_RECORD_BGR = (60, 60, 60)
_ABSENT_GT_BGR = (235, 235, 235)


def severity(row: TableRow) -> int:
    if row.reinit:
        return 4
    if not row.update_classifier:
        return 3
    if (row.radius_factor or 1.0) >= 1.5 or row.reset_vrv:
        return 2
    if (row.radius_factor or 1.0) > 1.0 or row.adjust_kalman:
        return 1
    return 0


def row_colour_bgr(row_id: int) -> tuple[int, int, int]:
    row = _ROWS[row_id]
    b, g, r = _SEVERITY_BGR[severity(row)]
    if row.source is RowSource.RULE:
        return (int(b * 0.6), int(g * 0.6), int(r * 0.6))
    return (b, g, r)


def _hex(bgr: tuple[int, int, int]) -> str:
    b, g, r = bgr
    return f"#{r:02x}{g:02x}{b:02x}"


_ROWS: dict[int, TableRow] = {r.row_id: r for r in POLICY.values()}


# ---------------------------------------------------------------------------------------------------
# Series


@dataclass(frozen=True)
class FeedbackSeries:
    """Per-frame feedback values over a whole sequence (length ``n``); NaN / 0 where no record."""

    n: int
    covered: np.ndarray  # bool: the run has a feedback record for this frame
    measures: Mapping[str, np.ndarray]  # per Table 1 measure (by its record field): its values, NaN if not measured
    row_id: np.ndarray  # int, 0 = no record
    lost: np.ndarray  # bool: mode LOST or RECOVERING (target reported absent)
    records: tuple[FeedbackRecord | None, ...]

    @property
    def d_cd(self) -> np.ndarray:
        return self.measures["d_cd_px"]

    @property
    def d_d(self) -> np.ndarray:
        return self.measures["d_d_px"]

    @property
    def s_hist(self) -> np.ndarray:
        return self.measures["s_hist"]

    @classmethod
    def from_records(cls, records: Seq[FrameRecord], n: int) -> FeedbackSeries:
        """Collect the feedback records of a run. Records without one (other trackers) leave gaps."""
        measures = {m.field: np.full(n, np.nan) for m in fbk.MEASURES}
        row_id = np.zeros(n, dtype=np.int16)
        lost = np.zeros(n, dtype=bool)
        covered = np.zeros(n, dtype=bool)
        per_frame: list[FeedbackRecord | None] = [None] * n
        for r in records:
            fb = r.detail
            if not isinstance(fb, FeedbackRecord):
                continue
            if not 0 <= r.index < n:
                raise ValueError(f"feedback record for frame {r.index} outside the sequence (0..{n - 1})")
            i = r.index
            covered[i] = True
            per_frame[i] = fb
            for m in fbk.MEASURES:
                value = m.value(fb)
                measures[m.field][i] = math.nan if value is None else value
            row_id[i] = fb.row_id
            lost[i] = fb.mode is not Mode.TRACKING
        return cls(n, covered, measures, row_id, lost, tuple(per_frame))

    def row_counts(self) -> dict[int, int]:
        ids, counts = np.unique(self.row_id[self.covered], return_counts=True)
        return {int(i): int(c) for i, c in zip(ids, counts)}


# ---------------------------------------------------------------------------------------------------
# Transitions

@dataclass(frozen=True)
class Transition:
    frame: int
    from_row: int
    to_row: int
    from_mode: Mode
    to_mode: Mode
    why: str  # which measure crossed which threshold, e.g. "d_CD 12.4 rose above λ0 = 10"

    @property
    def label(self) -> str:
        mode = f" [{self.from_mode.value}→{self.to_mode.value}]" if self.from_mode is not self.to_mode else ""
        return f"#{self.frame}: row {self.from_row} → {self.to_row}{mode} — {self.why}"


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3g}"


def explain_change(prev: FeedbackRecord, cur: FeedbackRecord, params: FeedbackParams) -> str:
    """Which measures changed band between two frames, and across which boundary."""
    parts = []
    a, b = Cell(*prev.cell), Cell(*cur.cell)
    for m in fbk.MEASURES:
        ba, bb = getattr(a, m.key), getattr(b, m.key)
        if ba == bb:
            continue
        value = m.value(cur)
        if value is None:
            parts.append(f"{m.name} not measured (worst band)")
            continue
        names, bounds = m.symbols(), m.thresholds(params)
        if bb > ba:
            # Rose: crossed every boundary from the old band's upper edge up to the new band's lower edge.
            crossed = [f"{names[k]} = {bounds[k]:g}" for k in range(ba, bb)]
            parts.append(f"{m.name} {_fmt(value)} rose above {', '.join(crossed)}")
        else:
            crossed = [f"{names[k]} = {bounds[k]:g}" for k in range(bb, ba)]
            parts.append(f"{m.name} {_fmt(value)} fell below {', '.join(crossed)}")
    if cur.mode is not prev.mode or not parts:
        parts.append(f"event {cur.event.value}")
    return "; ".join(parts)


def transitions(series: FeedbackSeries, params: FeedbackParams) -> list[Transition]:
    """Every frame where the fired row or the mode differs from the previous covered frame."""
    out: list[Transition] = []
    prev: FeedbackRecord | None = None
    for i, rec in enumerate(series.records):
        if rec is None:
            prev = None  # a gap (start of the run): the next record starts fresh
            continue
        if prev is not None and (rec.row_id != prev.row_id or rec.mode is not prev.mode):
            out.append(Transition(i, prev.row_id, rec.row_id, prev.mode, rec.mode, explain_change(prev, rec, params)))
        prev = rec
    return out


# ---------------------------------------------------------------------------------------------------
# Table 1


def _action_summary(row: TableRow) -> str:
    bits = []
    if row.reinit:
        bits.append("Reinit")
    else:
        f = row.radius_factor or 1.0
        bits.append("γ0" if f == 1.0 else f"{f:g}γ0")
    if row.adjust_kalman:
        bits.append("α,β")
    if row.reset_vrv:
        bits.append("reset VR-V")
    bits.append("update" if row.update_classifier else "no update")
    return ", ".join(bits)


def table1_html(current: Cell | None, counts: dict[int, int] | None = None, mode: Mode | None = None) -> str:
    """All 18 cells: rows = (s_hist band, d_D band), columns = d_CD band.

    Paper rows are marked ``P`` and drawn with a solid border, rule-filled rows ``R`` with a dashed
    one; the current frame's cell has a thick outline. ``counts`` adds how often each row fired.
    """
    counts = counts or {}
    cd_head, dd_head, sh_head = (m.band_labels() for m in fbk.MEASURES[:3])
    css_cell = "padding:2px 4px;font-size:11px;line-height:1.2;text-align:center;"
    out = ['<table style="border-collapse:separate;border-spacing:2px;width:100%">']
    out.append('<tr><th style="font-size:10px"></th>' + "".join(
        f'<th style="font-size:10px;font-weight:600">{html.escape(h)}</th>' for h in cd_head) + "</tr>")
    for sh in range(3):
        for dd in range(2):
            out.append(f'<tr><th style="font-size:10px;text-align:left;font-weight:600">'
                       f"{html.escape(sh_head[sh])}<br>{html.escape(dd_head[dd])}</th>")
            for cd in range(3):
                cell = Cell(cd, dd, sh)
                row = POLICY[cell]
                colour = _hex(row_colour_bgr(row.row_id))
                paper = row.source is RowSource.PAPER
                border = "2px solid #222" if paper else "2px dashed #777"
                here = current == cell
                if here:
                    border = "4px solid #0050ff"
                mark = "P" if paper else "R"
                n = counts.get(row.row_id, 0)
                title = html.escape(row.text)
                cls = "ctrack-cell-current" if here else "ctrack-cell"
                out.append(
                    f'<td class="{cls}" data-row="{row.row_id}" title="{title}" '
                    f'style="{css_cell}background:{colour};border:{border};color:#111">'
                    f"<b>{row.row_id}</b><sup>{mark}</sup><br>{html.escape(_action_summary(row))}"
                    + (f"<br><small>{n} fr</small>" if counts else "")
                    + "</td>"
                )
            out.append("</tr>")
    out.append("</table>")
    legend = "P = the paper's Table 1 row; R = filled by rule (most conservative dominated paper rows)."
    if mode is not None and mode is not Mode.TRACKING:
        legend = f"<b>mode: {mode.value}</b> — target reported absent. " + legend
    out.append(f'<div style="font-size:10px;color:#555">{legend}</div>')
    return "".join(out)


_REPORT_TEXT = {
    Report.TARGET: "the tracker's",
    Report.LAST_SEEN: "the last one (target going out of sight)",
    Report.TENTATIVE: "tentative (recovery not yet confirmed)",
    Report.ABSENT: "none (absent)",
}


def actions_html(frame: int, record: FeedbackRecord | None) -> str:
    """The actions the feedback took on one frame (γ used, α/β, update, VR-V reset, reinit)."""
    if record is None:
        return f"<div><b>frame {frame}</b>: no feedback record (not in the run, or not the rgbd tracker)</div>"
    row = _ROWS[record.row_id]
    src = "paper" if row.source is RowSource.PAPER else "filled by rule"
    yes = lambda b: "yes" if b else "no"  # noqa: E731
    items = [
        ("cell (d_CD, d_D, s_hist bands)", str(tuple(record.cell))),
        ("row", f"{record.row_id} ({src})"),
        ("mode", f"{record.prev_mode.value} → {record.mode.value} ({record.event.value})"),
        ("reported box", _REPORT_TEXT[record.report]),
        ("d_CD / d_D", f"{_fmt(record.d_cd_px)} px / {_fmt(record.d_d_px)} px"),
        ("s_hist", _fmt(record.s_hist)),
        ("γ used → next", f"{record.radius_px:.1f} → {record.next_radius_px:.1f} px"),
        ("α / β", f"{record.alpha:.3g} / {record.beta:.3g}"),
        ("classifier update", yes(record.classifier_updated)),
        ("VR-V reset", yes(record.vrv_reset) + (" (it was on a nearer surface)" if record.vrv_rejected_xy else "")),
        ("reinitialised", yes(record.reinitialised)),
        ("CT re-learnt at VR-V", yes(record.ct_reset)),
        ("scale", f"{record.scale:.2f}"),
    ]
    rows = "".join(
        f'<tr><td style="font-size:11px;color:#555;padding-right:6px">{html.escape(k)}</td>'
        f'<td style="font-size:11px"><b>{html.escape(v)}</b></td></tr>'
        for k, v in items
    )
    return f'<div style="font-size:12px"><b>frame {frame}</b></div><table>{rows}</table>'


# ---------------------------------------------------------------------------------------------------
# Timeline strip


def timeline_image(
    series: FeedbackSeries,
    iou: np.ndarray | None,
    gt_absent: np.ndarray | None,
    *,
    width: int = 600,
    height: int = 56,
    cursor: int | None = None,
) -> np.ndarray:
    """An H×W×3 uint8 BGR strip: each column is the frame under it (``frame_at`` inverts this).

    Top band (3/4 of the height): the fired row's colour (purple while lost, grey with no record).
    Over it, GT IoU as a black polyline (0 at the bottom of the band, 1 at the top).
    Bottom band: white where the GT says the target is absent. A blue line marks ``cursor``.
    """
    if series.n == 0:
        raise ValueError("timeline of an empty sequence")
    colours = np.empty((series.n, 3), dtype=np.uint8)
    colours[:] = _NO_RECORD_BGR
    for rid in np.unique(series.row_id[series.covered]):
        colours[series.covered & (series.row_id == rid)] = row_colour_bgr(int(rid))
    colours[series.covered & series.lost] = _LOST_BGR
    # Column x shows frame floor(x * n / width): the same rule frame_at uses.
    cols = (np.arange(width) * series.n) // width
    band_h = max(int(height * 0.75), 1)
    img = np.zeros((height, width, 3), dtype=np.uint8)
    img[:band_h] = colours[cols][None, :, :]
    img[band_h:] = (30, 30, 30)
    if gt_absent is not None:
        absent_cols = np.asarray(gt_absent, dtype=bool)[cols]
        img[band_h:, absent_cols] = _ABSENT_GT_BGR
    if iou is not None:
        v = np.asarray(iou, dtype=float)[cols]
        ok = ~np.isnan(v)
        ys = np.round((band_h - 2) * (1.0 - np.clip(np.where(ok, v, 0.0), 0.0, 1.0))).astype(np.int32) + 1
        # Draw contiguous scored runs as polylines (gaps where IoU is unscored).
        xs = np.arange(width, dtype=np.int32)
        edges = np.flatnonzero(np.diff(np.concatenate(([0], ok.astype(np.int8), [0]))))
        for s, e in zip(edges[::2], edges[1::2]):
            pts = np.stack([xs[s:e], ys[s:e]], axis=1).reshape(-1, 1, 2)
            cv2.polylines(img, [pts], False, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.line(img, (0, band_h // 2), (width - 1, band_h // 2), (110, 110, 110), 1)  # IoU = 0.5
    if cursor is not None:
        draw_cursor(img, cursor, series.n)
    return img


def cursor_columns(cursor: int, n: int, width: int) -> tuple[int, int] | None:
    """The strip columns [x0, x1] showing frame ``cursor`` (None outside 0..n-1)."""
    if not 0 <= cursor < n:
        return None
    x0 = (cursor * width) // n
    return x0, max(((cursor + 1) * width) // n - 1, x0)


def draw_cursor(img: np.ndarray, cursor: int, n: int, colour: tuple[int, int, int] = (255, 80, 0)) -> None:
    """Mark frame ``cursor`` on a strip from :func:`timeline_image` (in place; draw on a copy to
    move the cursor without recomputing the strip). ``colour`` is in the strip's channel order
    (BGR blue by default; pass ``(0, 80, 255)`` on an RGB copy)."""
    span = cursor_columns(cursor, n, img.shape[1])
    if span is not None:
        cv2.rectangle(img, (span[0] - 1, 0), (span[1] + 1, img.shape[0] - 1), colour, 2)


#: The frame under a click at horizontal position ``u`` in [0, 1] across the strip (the band's rule).
frame_at = render.band_frame


def legend_html() -> str:
    """Colour key of the timeline: one swatch per severity, plus lost / no record / absent."""
    names = ("γ0, update", "1.2γ0 / α,β", "1.5γ0 / reset VR-V", "no update", "reinit")
    sw = "display:inline-block;width:10px;height:10px;margin:0 2px 0 6px;vertical-align:middle"
    parts = [f'<span style="{sw};background:{_hex(c)}"></span>{html.escape(t)}' for c, t in zip(_SEVERITY_BGR, names)]
    parts.append(f'<span style="{sw};background:{_hex(_LOST_BGR)}"></span>lost')
    parts.append(f'<span style="{sw};background:{_hex(_NO_RECORD_BGR)}"></span>no record')
    parts.append(f'<span style="{sw};background:{_hex(_ABSENT_GT_BGR)};border:1px solid #999"></span>GT absent')
    # Each swatch stays on the line of its name when the legend wraps.
    parts = [f'<span style="white-space:nowrap">{p}</span> ' for p in parts]
    return ('<div style="font-size:10px;line-height:1.6"><b>Timeline</b> (the strip under the image; click a '
            "frame on it to jump there): " + "".join(parts)
            + " · black line: GT IoU (grey = 0.5); darker = rule-filled row</div>")


# ---------------------------------------------------------------------------------------------------
# Plots


@dataclass(frozen=True)
class PlotSpec:
    """One measure's plot: its values and its threshold lines (name, value)."""

    title: str
    unit: str
    values: np.ndarray
    thresholds: tuple[tuple[str, float], ...]


def threshold_lines(series: FeedbackSeries, params: FeedbackParams) -> tuple[PlotSpec, ...]:
    """One plot per measure with its thresholds taken from ``params`` (the sliders' values, not the run's)."""
    return tuple(
        PlotSpec(m.name, m.unit, series.measures[m.field], tuple(zip(m.symbols(), m.thresholds(params))))
        for m in fbk.MEASURES
    )


def plot_arrays(spec: PlotSpec) -> tuple[np.ndarray, ...]:
    """uPlot data: x = frame, the measure, then one constant series per threshold."""
    n = spec.values.shape[0]
    x = np.arange(n, dtype=np.float64)
    return (x, spec.values.astype(np.float64)) + tuple(np.full(n, float(v)) for _, v in spec.thresholds)


MARKER_FRAMES = 150
"""The plots' frame marker is at least 1/``MARKER_FRAMES`` of the sequence wide (about 2 px on the
side panel's plots), so it stays visible on a long sequence."""


def frame_marker(frame: int, n: int, top: float) -> np.ndarray:
    """The plots' marker series at ``frame``: ``top`` on ``frame`` and the next ``max(1, n //
    MARKER_FRAMES)`` frames (moved left at the end), 0 elsewhere, so the area filled under it is a
    bar from 0 to ``top``. Not NaN elsewhere: uPlot breaks lines only at null, which a binary float
    array cannot hold, and fills a NaN-broken series across the whole plot."""
    out = np.zeros(n)
    if n >= 2 and 0 <= frame < n:
        span = max(1, n // MARKER_FRAMES)
        k = min(frame, n - 1 - span)
        out[k:k + span + 1] = top
    return out


def plot_range(spec: PlotSpec) -> tuple[float, float]:
    """y range showing all the data and every threshold line with 10 % headroom; 0 at the bottom."""
    finite = spec.values[np.isfinite(spec.values)]
    top = max([float(finite.max()) if finite.size else 0.0] + [float(v) for _, v in spec.thresholds] + [1e-6])
    return (0.0, top * 1.1)


def cells_fired(series: FeedbackSeries) -> set[Cell]:
    """The distinct cells the run visited (a test of coverage, and what the table can shade)."""
    return {Cell(*r.cell) for r in series.records if r is not None}


assert len(ALL_CELLS) == 18  # the table layout above is written for 3 × 2 × 3 bands
