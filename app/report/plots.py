"""Figures of an evaluation (matplotlib ``Figure`` objects drawn by Agg: no pyplot, no global state, no display).

* Success plot (OTB style): success rate over IoU thresholds 0…1, AUC in the legend.
* Precision plot: precision over centre-error thresholds 0…50 px, P@20 in the legend.
* Tracking precision/recall (``vot-lt``): Pr over Re across confidence thresholds, F in the legend.
* Feedback strip (``rgbd``): per frame the IoU, the Table 1 row that fired and the feedback mode.

Legends are sorted by the plotted score, best first, as got10k's are; a tracker keeps its colour in
every figure.
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure  # drawn by the Agg renderer on savefig; pyplot (and a display) never used
from matplotlib.patches import Patch

from app.report.curves import Curves, Evaluation, SequenceResult, evaluate_records
from app.report.records import ResultsRecord
from sessions.evaluate import PRECISION_PX, PRECISION_THRESHOLDS_PX, SUCCESS_THRESHOLDS, PrecisionRecall, evaluate

_PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
            "#17becf"]
_STYLES = ["-", "--", "-.", ":"]
MODE_COLOURS = {"tracking": "#2ca02c", "recovering": "#ff7f0e", "lost": "#d62728"}
PLOT_SIZE = (5.2, 3.6)
_MARGINS = {"left": 0.12, "right": 0.97, "top": 0.91, "bottom": 0.13}


def _style(names: tuple[str, ...], name: str) -> dict[str, str]:
    i = names.index(name)
    return {"color": _PALETTE[i % len(_PALETTE)], "linestyle": _STYLES[(i // len(_PALETTE)) % len(_STYLES)]}


def _curve_figure(x: np.ndarray, lines: dict[str, tuple[np.ndarray, float, str]], names: tuple[str, ...], *,
                  title: str, xlabel: str, ylabel: str, legend_title: str, legend_loc: str) -> Figure:
    """One line per tracker over ``x``; ``lines[name]`` = (y, score, score text), legend sorted by score."""
    fig = Figure(figsize=PLOT_SIZE)
    fig.subplots_adjust(**_MARGINS)
    ax = fig.add_subplot()
    for name in sorted(lines, key=lambda n: -_finite(lines[n][1])):
        y, _, text = lines[name]
        ax.plot(x, y, label=f"{name} [{text}]", **_style(names, name))
    ax.set(xlabel=xlabel, ylabel=ylabel, xlim=(x[0], x[-1]), ylim=(0, 1.02), title=title)
    ax.grid(True, alpha=0.4)
    ax.legend(title=legend_title, loc=legend_loc, fontsize="small")
    return fig


def success_figure(curves: dict[str, Curves], names: tuple[str, ...], title: str) -> Figure:
    """Success plot: one line per tracker, legend ``name [AUC]`` sorted by AUC."""
    return _curve_figure(SUCCESS_THRESHOLDS, {n: (c.success, c.auc, f"{c.auc:.3f}") for n, c in curves.items()}, names,
                         title=title, xlabel="Overlap threshold (IoU)", ylabel="Success rate", legend_title="AUC",
                         legend_loc="lower left")


def precision_figure(curves: dict[str, Curves], names: tuple[str, ...], title: str) -> Figure:
    """Precision plot: one line per tracker, legend ``name [P@20]`` (as a fraction) sorted by P@20."""
    fig = _curve_figure(PRECISION_THRESHOLDS_PX, {n: (c.precision, c.p20, f"{c.p20 / 100:.3f}") for n, c in curves.items()},
                        names, title=title, xlabel="Location error threshold (px)", ylabel="Precision",
                        legend_title="P@20", legend_loc="lower right")
    fig.axes[0].axvline(PRECISION_PX, color="0.6", linewidth=0.8)
    return fig


def precision_recall_figure(curves: dict[str, PrecisionRecall], names: tuple[str, ...], title: str) -> Figure:
    """VOT long-term tracking precision over recall, the best-F point marked, legend ``name [F]``."""
    fig = Figure(figsize=PLOT_SIZE)
    fig.subplots_adjust(**_MARGINS)
    ax = fig.add_subplot()
    for name in sorted(curves, key=lambda n: -curves[n].f_score):
        pr = curves[name]
        style = _style(names, name)
        ax.plot(pr.recall, pr.precision, label=f"{name} [{pr.f_score:.3f}]", **style)
        ax.plot([pr.recall_at_best], [pr.precision_at_best], "o", color=style["color"])
    ax.set(xlabel="Tracking recall", ylabel="Tracking precision", xlim=(0, 1), ylim=(0, 1.02), title=title)
    ax.grid(True, alpha=0.4)
    ax.legend(title="F", loc="lower left", fontsize="small")
    return fig


def feedback_strip_figure(record: ResultsRecord, title: str) -> Figure | None:
    """The first run's IoU, fired Table 1 row and feedback mode over frames; None without feedback."""
    run = record.runs[0]
    if run.feedback_row is None:
        return None
    frames = record.first_frame + np.arange(len(record.gt))
    ious = evaluate(record.gt, run.boxes).frames.iou
    rows = np.array([np.nan if r is None else r for r in run.feedback_row], dtype=float)
    modes = list(MODE_COLOURS)
    mode_idx = np.array([[modes.index(m) if m in modes else np.nan for m in (run.feedback_mode or ())]], dtype=float)
    fig = Figure(figsize=(10.4, 3.6))
    fig.subplots_adjust(left=0.06, right=0.99, top=0.91, bottom=0.2, hspace=0.25)
    ax_iou, ax_row, ax_mode = fig.subplots(3, 1, sharex=True, height_ratios=[2, 3, 0.6])
    ax_iou.plot(frames, ious, color="#1f77b4", linewidth=0.9)
    ax_iou.axhline(0.5, color="0.6", linewidth=0.8)
    ax_iou.set(ylabel="IoU", ylim=(0, 1.05), title=title)
    marker_pt2 = float(np.clip(4000 / max(len(frames), 1), 2, 30))  # visible on 60 frames, no smear on 3000
    ax_row.scatter(frames, rows, s=marker_pt2, c=np.where(rows <= 9, "#333333", "#9467bd"), marker="s", linewidths=0)
    ax_row.set(ylabel="Table 1 row", ylim=(0.5, max(18.5, np.nanmax(rows, initial=1) + 0.5)))
    ax_row.set_yticks([1, 3, 6, 9, 12, 15, 18])
    ax_row.grid(True, axis="y", alpha=0.3)
    ax_mode.imshow(mode_idx, aspect="auto", interpolation="nearest", cmap=ListedColormap(list(MODE_COLOURS.values())),
                   vmin=-0.5, vmax=len(modes) - 0.5, extent=(frames[0] - 0.5, frames[-1] + 0.5, 0, 1))
    ax_mode.set(yticks=[], ylabel="mode")
    ax_mode.set_xlabel("frame", loc="left")
    handles = [Patch(color=c, label=m) for m, c in MODE_COLOURS.items()]
    ax_mode.legend(handles=handles, loc="upper right", bbox_to_anchor=(1.0, -0.9), ncol=3, fontsize="small",
                   frameon=False)
    return fig


def _finite(v: float) -> float:
    return v if np.isfinite(v) else -np.inf


def figure_bytes(fig: Figure, fmt: str = "png", dpi: int = 110) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi)
    return buf.getvalue()


def evaluation_figures(ev: Evaluation) -> Iterator[tuple[str, str, Figure]]:
    """(file stem, caption, figure) of every plot: overall first, then per sequence."""
    yield from overall_figures(ev)
    for s in ev.sequences:
        yield from sequence_figures(ev, s)


def overall_figures(ev: Evaluation) -> Iterator[tuple[str, str, Figure]]:
    yield "success_overall", "Success plot, all sequences", success_figure(ev.overall, ev.names, _overall(ev, "Success"))
    yield ("precision_overall", "Precision plot, all sequences",
           precision_figure(ev.overall, ev.names, _overall(ev, "Precision")))
    if ev.long_term:
        yield ("precision_recall_overall", "Tracking precision/recall (VOT long-term), all sequences",
               precision_recall_figure(ev.long_term, ev.names, _overall(ev, "Tracking precision/recall")))


def sequence_figures(ev: Evaluation, sequence: str) -> Iterator[tuple[str, str, Figure]]:
    cells = {n: c for n in ev.names if (c := ev.cell(sequence, n)) is not None}
    stem = safe_stem(sequence)
    yield (f"success_{stem}", f"Success plot, {sequence}",
           success_figure({n: c.curves for n, c in cells.items()}, ev.names, f"Success — {sequence}"))
    yield (f"precision_{stem}", f"Precision plot, {sequence}",
           precision_figure({n: c.curves for n, c in cells.items()}, ev.names, f"Precision — {sequence}"))
    lt = {n: c.long_term for n, c in cells.items() if c.long_term is not None}
    if lt:
        yield (f"precision_recall_{stem}", f"Tracking precision/recall, {sequence}",
               precision_recall_figure(lt, ev.names, f"Tracking Pr/Re — {sequence}"))
    for n, c in cells.items():
        strip = feedback_strip(c, n)
        if strip is not None:
            yield (f"feedback_{stem}_{safe_stem(n)}", strip[0], strip[1])


def feedback_strip(cell: SequenceResult, name: str) -> tuple[str, Figure] | None:
    seed = cell.record.runs[0].seed
    caption = (f"{name} on {cell.record.sequence}: Table 1 row and feedback mode per frame (seed {seed}); "
               "rows 1–9 as printed in the paper (dark), 10–18 filled by rule (purple)")
    fig = feedback_strip_figure(cell.record, f"{name} — {cell.record.sequence}, seed {seed}")
    return None if fig is None else (caption, fig)


def _overall(ev: Evaluation, what: str) -> str:
    return f"{what} — {len(ev.sequences)} sequence{'s' * (len(ev.sequences) != 1)} ({ev.protocol.value})"


def safe_stem(name: str) -> str:
    """A file-name-safe form of a sequence or tracker name."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "unnamed"


def write_plots(records: list[ResultsRecord], out_dir: Path, protocol: str = "princeton",
                formats: tuple[str, ...] = ("png", "svg")) -> list[Path]:
    """Every figure of the records as PNG and SVG files in ``out_dir`` (``ctrack table --plots``)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, _caption, fig in evaluation_figures(evaluate_records(records, protocol)):
        for fmt in formats:
            path = out_dir / f"{stem}.{fmt}"
            fig.savefig(path, format=fmt, dpi=110)
            written.append(path)
    return written
