"""``ctrack report``'s document: one self-contained HTML file (plots as embedded PNG, inline CSS, no
script, no link outside the file), and optionally the same figures and table as a PDF."""

from __future__ import annotations

import base64
import html
import json
import math
import statistics
from collections.abc import Iterable
from datetime import UTC, datetime
from pathlib import Path

from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from app.report.curves import Evaluation, SequenceResult
from app.report.plots import evaluation_figures, figure_bytes, overall_figures, sequence_figures
from sessions.evaluate import Protocol, SeedSummary

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 1.5em auto; max-width: 1180px; color: #222; padding: 0 1em; }
h1 { font-size: 1.5em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ccc; } h3 { margin-bottom: .3em; }
table { border-collapse: collapse; margin: .6em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ccc; padding: .25em .55em; text-align: right; white-space: nowrap; }
th:first-child, td:first-child { text-align: left; } tr.mean td { font-weight: 600; background: #f4f4f4; }
figure { display: inline-block; margin: .3em .6em .3em 0; } figure img { max-width: 100%; }
figcaption { font-size: .85em; color: #555; } pre { background: #f6f6f6; padding: .6em; overflow-x: auto; }
code { font-size: .9em; } .note { color: #555; font-size: .9em; }
"""

_METRICS = (("sr", "SR %", 1), ("cle", "CLE px", 1), ("auc", "AUC", 3), ("p20", "P@20 %", 1))


def _stats(cell: SequenceResult, metric: str) -> SeedSummary:
    return SeedSummary.of([getattr(s, metric) for s in cell.scores])


def _fps(cell: SequenceResult) -> float:
    fps = [r.fps for r in cell.record.runs if math.isfinite(r.fps)]
    return statistics.median(fps) if fps else math.nan


def _fmt_fps(v: float) -> str:
    return "-" if not math.isfinite(v) else (f"{v:.0f}" if v >= 1000 else f"{v:.1f}")


def table_rows(ev: Evaluation) -> tuple[list[str], list[list[str]]]:
    """The per-sequence table: per tracker SR/CLE/AUC/P@20 (mean ± sd over seeds) and fps; a mean row."""
    header = ["sequence"] + [f"{n} {m}" for n in ev.names for _, m, _ in _METRICS] + [f"{n} fps" for n in ev.names]
    lt = ev.protocol is Protocol.VOT_LT
    if lt:
        header += [f"{n} {m}" for n in ev.names for m in ("Pr", "Re", "F")]
    rows = []
    for s in ev.sequences:
        row = [s]
        for n in ev.names:
            c = ev.cell(s, n)
            row += ["-"] * len(_METRICS) if c is None else [_stats(c, k).format(d) for k, _, d in _METRICS]
        row += [_fmt_fps(_fps(c)) if (c := ev.cell(s, n)) else "-" for n in ev.names]
        if lt:
            for n in ev.names:
                c = ev.cell(s, n)
                pr = c.long_term if c else None
                row += ["-"] * 3 if pr is None else [f"{pr.precision_at_best:.3f}", f"{pr.recall_at_best:.3f}",
                                                      f"{pr.f_score:.3f}"]
        rows.append(row)
    mean = ["mean"]
    for n in ev.names:
        for k, _, d in _METRICS:
            per_seq = [_stats(c, k).mean for s in ev.sequences if (c := ev.cell(s, n))]
            mean.append(SeedSummary.of(per_seq).format(d).split(" ±")[0])
    mean += [_fmt_fps(statistics.median(v) if (v := [f for s in ev.sequences if (c := ev.cell(s, n))
                                                        for f in [_fps(c)] if math.isfinite(f)]) else math.nan)
             for n in ev.names]
    if lt:
        for n in ev.names:
            pr = ev.long_term[n]
            mean += [f"{pr.precision_at_best:.3f}", f"{pr.recall_at_best:.3f}", f"{pr.f_score:.3f}"]
    rows.append(mean)
    return header, rows


def _table_html(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    mean_row = ' class="mean"'
    body = "".join(
        f"<tr{mean_row if i == len(rows) - 1 else ''}>" + "".join(f"<td>{html.escape(v)}</td>" for v in r) + "</tr>"
        for i, r in enumerate(rows))
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _figure_html(caption: str, fig: Figure) -> str:
    data = base64.b64encode(figure_bytes(fig, "png")).decode("ascii")
    alt = html.escape(caption)
    return f'<figure><img src="data:image/png;base64,{data}" alt="{alt}"><figcaption>{alt}</figcaption></figure>'


def _provenance(ev: Evaluation) -> str:
    records = [c.record for c in ev.cells.values()]
    commands = list(dict.fromkeys(r.command for r in records if r.command))
    versions = list(dict.fromkeys(r.software_version for r in records if r.software_version))
    parts = ["<h2>How these results were made</h2>", "<h3>Command lines</h3>"]
    parts += [f"<pre>{html.escape(c)}</pre>" for c in commands] or ['<p class="note">not recorded</p>']
    parts.append("<h3>Software</h3><ul>" + "".join(f"<li><code>{html.escape(v)}</code></li>" for v in versions)
                 + "</ul>" if versions else '<h3>Software</h3><p class="note">not recorded</p>')
    parts.append("<h3>Parameter sets</h3>")
    for name in ev.names:
        sets = list(dict.fromkeys(json.dumps(r.params, indent=1, sort_keys=True) for r in records
                                  if r.name == name and r.params is not None))
        for k, text in enumerate(sets):
            suffix = f" (set {k + 1} of {len(sets)})" if len(sets) > 1 else ""
            parts.append(f"<details><summary>{html.escape(name)}{suffix}</summary><pre>{html.escape(text)}</pre></details>")
    parts.append("<h3>Inputs</h3><table><thead><tr><th>sequence</th><th>tracker</th><th>seeds</th><th>frames</th>"
                 "<th>source</th><th>from</th></tr></thead><tbody>")
    for r in records:
        seeds = ", ".join("-" if s is None else str(s) for s in r.seeds)
        parts.append(f"<tr><td>{html.escape(r.sequence)}</td><td>{html.escape(r.name)}</td><td>{seeds}</td>"
                     f"<td>{len(r.gt)}</td><td>{html.escape(r.source)}</td><td>{html.escape(r.where)}</td></tr>")
    parts.append("</tbody></table>")
    return "\n".join(parts)


def render_html(ev: Evaluation, title: str = "ctrack report") -> str:
    """The whole report as one HTML string."""
    now = datetime.now(tz=UTC).strftime("%Y-%m-%d %H:%M:%SZ")
    header, rows = table_rows(ev)
    seeds = sorted({len(c.record.runs) for c in ev.cells.values()})
    spread = f"mean ± sd over {'/'.join(map(str, seeds))} seeds" if max(seeds) > 1 else "one seed"
    parts = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="note">{len(ev.names)} tracker(s) × {len(ev.sequences)} sequence(s); protocol '
        f"<b>{ev.protocol.value}</b>; generated {now}.</p>",
        "<h2>All sequences</h2>",
        '<p class="note">Curves are the mean over seeds per sequence, then the mean over sequences (each '
        "sequence weighs the same, as in the OTB toolkit and got10k). Success: fraction of frames with IoU "
        "&gt; t; AUC is its mean over t = 0, 0.05, …, 1. Precision: fraction of frames with centre error "
        "≤ t px; P@20 at 20 px.</p>",
        *(_figure_html(cap, fig) for _, cap, fig in overall_figures(ev)),
        "<h2>Per sequence</h2>",
        f'<p class="note">SR/CLE/AUC/P@20: {spread}; fps: median over seeds, tracker only (decoding excluded).</p>',
        _table_html(header, rows),
    ]
    for s in ev.sequences:
        parts.append(f"<h3>{html.escape(s)}</h3>")
        parts += [_figure_html(cap, fig) for _, cap, fig in sequence_figures(ev, s)]
    parts.append(_provenance(ev))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_pdf(ev: Evaluation, path: Path, title: str = "ctrack report") -> None:
    """The report's table and every figure, one page each."""
    header, rows = table_rows(ev)
    with PdfPages(path) as pdf:
        pdf.savefig(_table_page(title, ev, header, rows))
        for _, _, fig in evaluation_figures(ev):
            pdf.savefig(fig)


def _table_page(title: str, ev: Evaluation, header: list[str], rows: list[list[str]]) -> Figure:
    fig = Figure(figsize=(11.7, 8.3))
    fig.text(0.03, 0.96, title, fontsize=14, weight="bold", va="top")
    fig.text(0.03, 0.92, f"protocol {ev.protocol.value}; " + "; ".join(_commands(ev)), fontsize=7, va="top",
             wrap=True)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.86))
    ax.axis("off")
    table = ax.table(cellText=rows, colLabels=header, loc="upper left", cellLoc="right")
    table.auto_set_font_size(False)
    table.set_fontsize(6)
    table.auto_set_column_width(list(range(len(header))))
    return fig


def _commands(ev: Evaluation) -> Iterable[str]:
    return dict.fromkeys(c.record.command for c in ev.cells.values() if c.record.command)
