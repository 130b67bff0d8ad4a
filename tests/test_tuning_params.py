"""app.tuning.params_model / params_panel: the panel is generated from the dataclass metadata."""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import pytest
import viser

from app.tuning import params_model as pm
from app.tuning.params_panel import ParamsPanel
from tracker import registry
from tracker.feedback import FeedbackParams
from tracker.params import param, validate


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class Inner:
    rate: float = param(0.5, unit="", lo=0.0, hi=1.0, symbol="λ", group="learning", doc="rate")
    count: int = param(50, unit="", lo=1, hi=500, doc="count")

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class Outer:
    radius_px: float = param(10.0, unit="px", lo=1.0, hi=100.0, step=0.5, symbol="γ0", doc="radius")
    open_ended: float = param(2.0, unit="s", lo=0.0, doc="no upper bound")
    on: bool = param(True, doc="switch")
    colour: Colour = param(Colour.RED, doc="choice")
    inner: Inner = param(Inner(), doc="nested")

    def __post_init__(self) -> None:
        validate(self)


def test_fields_follow_the_dataclasses_with_nested_groups():
    fields = pm.fields_of(Outer)
    assert [f.path for f in fields] == ["radius_px", "open_ended", "on", "colour", "inner.rate", "inner.count"]
    by = {f.path: f for f in fields}
    assert by["inner.rate"].group_path == ("inner", "learning") and by["inner.count"].group_path == ("inner",)
    assert [by[p].kind for p in ("radius_px", "open_ended", "on", "colour")] == [
        pm.WidgetKind.SLIDER, pm.WidgetKind.NUMBER, pm.WidgetKind.CHECKBOX, pm.WidgetKind.DROPDOWN]
    assert by["radius_px"].label == "γ0 radius [px]"  # symbol first, unit suffix not repeated
    assert by["radius_px"].step == 0.5  # declared
    assert by["inner.count"].step == 1.0  # integer
    assert by["inner.rate"].step == 0.01  # 1/100 of the range, rounded
    assert "Range 1…100 px." in by["radius_px"].hint and "Range 0…∞ s." in by["open_ended"].hint


def test_every_registered_tracker_has_a_panel_description():
    for name in registry.names():
        spec = registry.get(name)
        for f in pm.fields_of(spec.params_type):
            # Every leaf has a widget kind and a doc: nothing is re-declared in the UI.
            assert f.info.doc, f"{name}.{f.path} has no doc"
            assert pm.widget_value(f, spec.default_params()) is not None


def test_rgbd_feedback_constants_have_the_paper_symbols():
    fields = {f.path: f for f in pm.fields_of(registry.get("rgbd").params_type)}
    symbols = {fields[p].info.symbol for p in ("feedback.lambda0_px", "feedback.lambda1_px", "feedback.eps0_px",
                                                "feedback.delta0", "feedback.delta1")}
    assert symbols == {"λ0", "λ1", "ε0", "δ0", "δ1"}
    assert fields["feedback.lambda0_px"].group_path == ("feedback", "bands")


def test_with_value_coerces_and_validates():
    fields = {f.path: f for f in pm.fields_of(Outer)}
    p = pm.with_value(Outer(), fields["inner.count"], 7.0)
    assert p.inner.count == 7 and isinstance(p.inner.count, int)
    assert pm.with_value(Outer(), fields["colour"], "blue").colour is Colour.BLUE
    with pytest.raises(ValueError, match="Outer.radius_px: expected <= 100"):
        pm.with_value(Outer(), fields["radius_px"], 500.0)
    a, b = Outer(), pm.with_value(Outer(), fields["inner.rate"], 0.25)
    assert pm.differences(a, b, list(fields.values())) == [("inner.rate", 0.5, 0.25)]


@pytest.fixture
def gui():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server.gui
    server.stop()


def test_panel_edits_replace_params_and_report_the_field(gui):
    changes = []
    panel = ParamsPanel(gui, FeedbackParams(), on_change=lambda f, p: changes.append((f and f.path, p)),
                        on_error=lambda m: changes.append(("error", m)))
    panel.handle("lambda0_px").value = 12.5
    assert panel.params.lambda0_px == 12.5 and isinstance(panel.params, FeedbackParams)
    assert changes[-1][0] == "lambda0_px" and changes[-1][1] is panel.params


def test_panel_rejects_values_the_dataclass_rejects_and_reverts_the_widget(gui):
    errors: list[str] = []
    panel = ParamsPanel(gui, FeedbackParams(), on_change=lambda f, p: None, on_error=errors.append)
    h = panel.handle("lambda0_px")
    h.value = FeedbackParams().lambda1_px + 5  # λ0 ≥ λ1 is invalid
    assert errors and "expected λ0 < λ1" in errors[0]
    assert panel.params == FeedbackParams() and h.value == FeedbackParams().lambda0_px


def test_read_only_panel_refuses_edits_server_side(gui):
    errors: list[str] = []
    changes = []
    panel = ParamsPanel(gui, FeedbackParams(), on_change=lambda f, p: changes.append(p), on_error=errors.append,
                        editable=False)
    h = panel.handle("delta1")
    assert h.disabled
    h.value = 0.9  # what a crafted client message would do
    assert changes == [] and errors == ["viewers cannot change parameters"]
    assert panel.params.delta1 == FeedbackParams().delta1 and h.value == FeedbackParams().delta1


def test_set_params_updates_widgets_with_one_change_event(gui):
    changes = []
    panel = ParamsPanel(gui, FeedbackParams(), on_change=lambda f, p: changes.append(f), on_error=print)
    new = dataclasses.replace(FeedbackParams(), lambda0_px=5.0, delta0=0.1)
    panel.set_params(new)
    assert changes == [None]
    assert panel.handle("lambda0_px").value == 5.0 and panel.handle("delta0").value == 0.1
    panel.set_params(FeedbackParams(), notify=False)
    assert changes == [None] and panel.params == FeedbackParams()
    with pytest.raises(ValueError, match="panel shows FeedbackParams"):
        panel.set_params(Outer())


def test_slider_range_is_fine_where_the_default_is_far_below_the_declared_maximum():
    fields = {f.path: f for f in pm.fields_of(registry.get("rgbd").params_type)}
    lam0 = fields["feedback.lambda0_px"]  # 10 px of 0…500: a drag over 500 px moved it ~1 px per pixel
    assert lam0.full_range == (0.0, 500.0)
    assert lam0.slider_range() == (0.0, 50.0)
    assert lam0.slider_range(120.0) == (0.0, 500.0)  # a value beyond the fine range gets a range that holds it
    assert fields["feedback.lambda0_px"].slider_range(30.0)[1] >= 30.0
    assert fields["feedback.delta0"].slider_range() == (0.0, 1.0)  # 0.25 of 0…1 is not far below
    gamma = pm.with_symbol(list(fields.values()), "γ")
    assert [f.path for f in gamma] == ["ct_kalman.ct.search_radius_px", "feedback.lost_radius_factor"]
    assert pm.inside(registry.get("rgbd").params_type, FeedbackParams) == "feedback."
    assert pm.inside(FeedbackParams, FeedbackParams) == ""
    assert pm.inside(registry.get("ct").params_type, FeedbackParams) is None


def test_panel_of_some_fields_starts_on_fine_ranges_and_switches_to_the_declared_ones(gui):
    changes = []
    panel = ParamsPanel(gui, FeedbackParams(), on_change=lambda f, p: changes.append(p), on_error=print,
                        only=["lambda1_px", "lambda0_px"], title=None)
    assert [f.path for f in panel.fields] == ["lambda1_px", "lambda0_px"]
    h = panel.handle("lambda0_px")
    assert (h.min, h.max) == (0.0, 50.0)
    assert panel.full_ranges is not None and not panel.full
    panel.full_ranges.value = True
    assert (h.min, h.max) == (0.0, 500.0)
    panel.full_ranges.value = False
    # A value set from outside (another panel, a preset) beyond the fine range widens the slider first.
    panel.set_params(dataclasses.replace(FeedbackParams(), lambda0_px=80.0, lambda1_px=200.0), notify=False)
    assert h.value == 80.0 and h.max >= 80.0
    with pytest.raises(ValueError, match="has no parameter nope"):
        ParamsPanel(gui, FeedbackParams(), on_change=print, on_error=print, only=["nope"])
    panel.remove()
