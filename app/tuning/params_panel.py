"""The parameter panel: widgets generated from a tracker's parameter dataclass, grouped as in the code.

Nothing about a parameter is declared here: the widget kind, range, step, label (paper symbol
first) and hint come from :mod:`app.tuning.params_model`, i.e. from ``tracker.params.param``
metadata. The panel exposes one typed property, :attr:`ParamsPanel.params`, and calls
``on_change(field, params)`` for each accepted edit; a value the dataclass rejects (e.g. λ0 ≥ λ1)
reverts the widget and reports the dataclass's own message.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from typing import Any

from app.tuning import params_model as pm

ChangeCallback = Callable[["pm.ParamField | None", Any], None]
ErrorCallback = Callable[[str], None]


def full_ranges_hint(fine: Sequence[tuple[pm.ParamField, tuple[float, float]]]) -> str:
    """The "Full slider ranges" checkbox's hint, naming the first fine range (``ParamsPanel.fine_ranges``)."""
    f, (lo, hi) = fine[0]
    return (f"Sliders start on a fine range around their value ({f.label}: {lo:g}…{hi:g} of the "
            f"declared {f.full_range[0]:g}…{f.full_range[1]:g}). Tick for the declared ranges.")


class ParamsPanel:
    """Widgets for every leaf of ``params_type``, built in the caller's current GUI container.

    Args:
        gui: the tab's ``client.gui``.
        initial: the starting parameters (an instance of the tracker's params dataclass).
        on_change: ``(field, new_params)`` after an edit; ``field`` is None for a bulk change
            (preset, loaded set, reset).
        on_error: message for a rejected value.
        open_groups: group paths whose folders start expanded (default: the top-level groups).
        only: show just these fields (dotted paths, in this order) directly in the root folder, no
            group folders: the Feedback tab's sliders beside the plot they move.
        expand: whether the root folder starts open.
        title: the root folder's title; None puts the widgets in the caller's current container.
        range_toggle: False: no "Full slider ranges" checkbox of its own; the caller shows one for
            several panels and calls :meth:`set_full_ranges` (the Feedback tab's folds).
        full_ranges: with ``range_toggle=False``, whether the sliders start on their declared ranges.

    Sliders whose default sits far below the declared maximum start on a fine range
    (:meth:`~app.tuning.params_model.ParamField.slider_range`); the panel's "Full slider ranges"
    checkbox switches them to the declared ranges (a value typed beyond a slider's range is
    clamped by the browser, so the declared range must be reachable).
        editable: False builds disabled widgets (viewers in presenter mode); edits are also refused
            in :meth:`_edited`, so a crafted message cannot change anything.
    """

    def __init__(
        self,
        gui: Any,
        initial: Any,
        *,
        on_change: ChangeCallback,
        on_error: ErrorCallback,
        editable: bool = True,
        title: str | None = "Parameters",
        open_groups: set[tuple[str, ...]] | None = None,
        only: Sequence[str] | None = None,
        expand: bool = True,
        range_toggle: bool = True,
        full_ranges: bool = False,
    ) -> None:
        self._gui = gui
        self._params = initial
        self._on_change = on_change
        self._on_error = on_error
        self.editable = editable
        every = pm.fields_of(type(initial))
        if only is None:
            self.fields = every
        else:
            by_path = {f.path: f for f in every}
            missing = [p for p in only if p not in by_path]
            if missing:
                raise ValueError(f"{type(initial).__name__} has no parameter {', '.join(missing)}")
            self.fields = [by_path[p] for p in only]
        self._flat = only is not None
        self._expand = expand
        self.full_ranges: Any = None  # the "Full slider ranges" checkbox, where a slider has a fine range
        self._range_toggle = range_toggle
        self._full = full_ranges  # the caller's toggle (range_toggle=False)
        self._handles: dict[str, Any] = {}
        self._lock = threading.RLock()
        self._suspend = 0  # > 0 while the panel itself writes widget values
        self._title = title
        self._open_groups = open_groups
        self._folder_of: dict[tuple[str, ...], Any] = {}
        self._build()

    # ---- public ---------------------------------------------------------------------------------

    @property
    def params(self) -> Any:
        """The current parameters (a frozen dataclass of the tracker's params type)."""
        return self._params

    def set_params(self, params: Any, *, notify: bool = True) -> None:
        """Show ``params`` (preset, saved set, the presenter's values) — one change event, not one per field."""
        if type(params) is not type(self._params):
            raise ValueError(f"parameters of type {type(params).__name__}, panel shows {type(self._params).__name__}")
        with self._lock:
            self._params = params
            self._suspend += 1
            try:
                for f in self.fields:
                    h = self._handles[f.path]
                    v = pm.widget_value(f, params)
                    if h.value != v:
                        if f.kind is pm.WidgetKind.SLIDER and not self.full and not h.min <= v <= h.max:
                            h.min, h.max = f.slider_range(v)  # widen before the value lands (no clamping)
                        h.value = v
            finally:
                self._suspend -= 1
        if notify:
            self._on_change(None, params)

    @property
    def full(self) -> bool:
        """Whether the sliders span their declared ranges (else the fine ones, where a field has one)."""
        if not self._range_toggle:
            return self._full
        return self.full_ranges is None or bool(self.full_ranges.value)

    def fine_ranges(self) -> list[tuple[pm.ParamField, tuple[float, float]]]:
        """The sliders that start on a fine range (narrower than the declared one), with that range."""
        fine = [(f, f.slider_range(pm.widget_value(f, self._params))) for f in self.fields
                if f.kind is pm.WidgetKind.SLIDER]
        return [(f, r) for f, r in fine if r != f.full_range]

    def set_full_ranges(self, full: bool) -> None:
        """The caller's "Full slider ranges" toggle (``range_toggle=False``): every slider to its
        declared (``full``) or its fine range."""
        self._full = bool(full)
        self._apply_ranges()

    def handle(self, path: str) -> Any:
        """The widget of one field (tests and the presenter follow logic)."""
        return self._handles[path]

    def remove(self) -> None:
        if self._root is not None:
            self._root.remove()
        else:
            for h in [*self._handles.values(), *([self.full_ranges] if self.full_ranges is not None else [])]:
                h.remove()
        self._handles.clear()

    # ---- building -------------------------------------------------------------------------------

    def _build(self) -> None:
        # Everything lives in one root folder (removed as one). Inside it, one folder per group path,
        # opened in field order so the layout follows the dataclasses.
        self._root = None if self._title is None else self._gui.add_folder(self._title, expand_by_default=self._expand)
        with self._root if self._root is not None else ExitStack():
            fine = self.fine_ranges()
            if fine and self._range_toggle:
                self.full_ranges = self._gui.add_checkbox("Full slider ranges", initial_value=False,
                                                          hint=full_ranges_hint(fine))
                self.full_ranges.on_update(lambda _: self._apply_ranges())
            if self._flat:
                for f in self.fields:
                    self._handles[f.path] = self._widget(f)
                return
            open_path: tuple[str, ...] = ()
            stack = ExitStack()
            try:
                for f in self.fields:
                    if f.group_path != open_path:
                        stack.close()
                        stack = ExitStack()
                        for depth, title in enumerate(f.group_path):
                            folder = self._folder(f.group_path[: depth + 1], title)
                            stack.enter_context(folder)
                        open_path = f.group_path
                    self._handles[f.path] = self._widget(f)
            finally:
                stack.close()

    def _folder(self, path: tuple[str, ...], title: str) -> Any:
        # Re-entering a group (a nested dataclass after its own sub-groups) reuses its folder.
        if path not in self._folder_of:
            expand = len(path) == 1 if self._open_groups is None else path in self._open_groups
            self._folder_of[path] = self._gui.add_folder(title.replace("_", " "), expand_by_default=expand)
        return self._folder_of[path]

    def _widget(self, f: pm.ParamField) -> Any:
        gui = self._gui
        value = pm.widget_value(f, self._params)
        disabled = not self.editable
        kind = f.kind
        if kind is pm.WidgetKind.CHECKBOX:
            h = gui.add_checkbox(f.label, initial_value=bool(value), hint=f.hint, disabled=disabled)
        elif kind is pm.WidgetKind.DROPDOWN:
            h = gui.add_dropdown(f.label, options=f.info.choices, initial_value=value, hint=f.hint, disabled=disabled)
        elif kind is pm.WidgetKind.SLIDER:
            lo, hi = f.full_range if self.full else f.slider_range(value)
            h = gui.add_slider(f.label, min=lo, max=hi, step=f.step, initial_value=float(value), hint=f.hint,
                               disabled=disabled)
        else:
            kwargs: dict[str, Any] = {}
            if f.info.lo is not None:
                kwargs["min"] = float(f.info.lo)
            if f.info.hi is not None:
                kwargs["max"] = float(f.info.hi)
            h = gui.add_number(f.label, initial_value=value, step=f.step, hint=f.hint, disabled=disabled, **kwargs)
        @h.on_update
        def _(_: Any, field: pm.ParamField = f, handle: Any = h) -> None:
            self._edited(field, handle)

        return h

    def _apply_ranges(self) -> None:
        """The "Full slider ranges" box changed: every slider to its declared or its fine range."""
        with self._lock:
            for f in self.fields:
                if f.kind is pm.WidgetKind.SLIDER:
                    h = self._handles[f.path]
                    h.min, h.max = f.full_range if self.full else f.slider_range(pm.widget_value(f, self._params))

    def _edited(self, f: pm.ParamField, handle: Any) -> None:
        with self._lock:
            if self._suspend:
                return
            if not self.editable:
                # Server-side refusal: put the presenter's value back whatever the browser sent.
                self._revert(f, handle)
                self._on_error("viewers cannot change parameters")
                return
            try:
                new = pm.with_value(self._params, f, handle.value)
            except (ValueError, TypeError) as err:
                self._revert(f, handle)
                self._on_error(str(err))
                return
            if new == self._params:
                return
            self._params = new
        self._on_change(f, new)

    def _revert(self, f: pm.ParamField, handle: Any) -> None:
        self._suspend += 1
        try:
            handle.value = pm.widget_value(f, self._params)
        finally:
            self._suspend -= 1
