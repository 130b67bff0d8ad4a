"""The Tune tab's success and precision plots of the current run (B) and the pinned one (A), as
``ctrack report`` draws them (the same :mod:`sessions.evaluate` curves: SR over IoU thresholds with the
AUC in the legend, precision over 0–50 px with P@20).

Display only (no editing callback), so viewers get it as it is.
"""

from __future__ import annotations

import numpy as np
from viser import uplot

from app.tuning.state import RunView, TuningEvent, TuningState
from app.web.context import ClientView, Panel
from sessions.evaluate import PRECISION_THRESHOLDS_PX, SUCCESS_THRESHOLDS

STROKE_B = "#e02020"  # the current run's red, as its boxes
STROKE_A = "#2a7fff"  # the pinned run's blue


def curve_series(view: RunView | None, tag: str) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(success curve, precision curve, legend) of a finished run's scored frames, or None."""
    if view is None or view.score is None or not view.done:
        return None
    score = view.score.score
    name = f"{tag} {view.run.request.tracker}"
    return (score.frames.success_curve(), score.frames.precision_curve(),
            f"{name} (AUC {score.auc:.3f}, P@20 {score.p20:.1f} %)")


class CurvesPanel(Panel):
    def __init__(self, view: ClientView) -> None:
        super().__init__(view)
        self.state = TuningState.of(view.ctx)
        gui = view.client.gui
        with gui.add_folder("Success and precision", expand_by_default=False):
            self.legend = gui.add_markdown("*Run the tracker to see its curves; pin a run to compare.*")
            self.success = gui.add_uplot(
                data=(SUCCESS_THRESHOLDS, np.zeros_like(SUCCESS_THRESHOLDS), np.zeros_like(SUCCESS_THRESHOLDS)),
                series=(uplot.Series(label="IoU threshold"), uplot.Series(label="B", stroke=STROKE_B, width=2),
                        uplot.Series(label="A", stroke=STROKE_A, width=2, dash=[5, 3])),
                scales={"x": uplot.Scale(time=False, range=(0.0, 1.0)), "y": uplot.Scale(range=(0.0, 1.0))},
                aspect=2.0, title="success plot", visible=False)
            self.precision = gui.add_uplot(
                data=(PRECISION_THRESHOLDS_PX, np.zeros_like(PRECISION_THRESHOLDS_PX),
                      np.zeros_like(PRECISION_THRESHOLDS_PX)),
                series=(uplot.Series(label="location error threshold (px)"),
                        uplot.Series(label="B", stroke=STROKE_B, width=2),
                        uplot.Series(label="A", stroke=STROKE_A, width=2, dash=[5, 3])),
                scales={"x": uplot.Scale(time=False, range=(0.0, 50.0)), "y": uplot.Scale(range=(0.0, 1.0))},
                aspect=2.0, title="precision plot", visible=False)
        self._unlisten = self.state.listen(self._on_state)
        self.refresh()

    def _on_state(self, kind: TuningEvent) -> None:
        if kind in (TuningEvent.RUN, TuningEvent.PIN, TuningEvent.SESSION):
            self.refresh()

    def refresh(self) -> None:
        b = curve_series(self.state.current, "B")
        a = curve_series(self.state.pinned, "A")
        if b is None and a is None:
            self.success.visible = self.precision.visible = False
            return
        nan_s, nan_p = np.full_like(SUCCESS_THRESHOLDS, np.nan), np.full_like(PRECISION_THRESHOLDS_PX, np.nan)
        self.success.data = (SUCCESS_THRESHOLDS, b[0] if b else nan_s, a[0] if a else nan_s)
        self.precision.data = (PRECISION_THRESHOLDS_PX, b[1] if b else nan_p, a[1] if a else nan_p)
        self.legend.content = "  \n".join(f"**{s[2]}**" for s in (b, a) if s is not None)
        self.success.visible = self.precision.visible = True

    def close(self) -> None:
        self._unlisten()
