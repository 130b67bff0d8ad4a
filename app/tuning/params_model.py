"""The parameter tree of a tracker, as the tuning panel edits it: every leaf field with its dotted path.

Built from ``tracker.params.describe`` only — units, ranges, steps, symbols and docs come from the
trackers' own dataclasses and are never re-declared here. Nested parameter dataclasses (``ct``,
``kalman``, ``feedback`` inside ``RGBDParams``) become sub-groups, so the panel mirrors the code.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Any

from tracker import params as tparams
from tracker.params import ParamInfo


class WidgetKind(enum.Enum):
    SLIDER = "slider"  # a number with both bounds: drag it
    NUMBER = "number"  # a number with an open range: type it
    CHECKBOX = "checkbox"
    DROPDOWN = "dropdown"  # enum choices


@dataclass(frozen=True)
class ParamField:
    """One editable leaf: ``path`` is dotted from the top params object (``feedback.lambda0``)."""

    path: str
    info: ParamInfo
    group_path: tuple[str, ...]  # nested dataclass names, then the field's declared group, if any

    @property
    def kind(self) -> WidgetKind:
        t = self.info.type
        if t is bool:
            return WidgetKind.CHECKBOX
        if self.info.choices is not None:
            return WidgetKind.DROPDOWN
        if self.info.lo is not None and self.info.hi is not None:
            return WidgetKind.SLIDER
        return WidgetKind.NUMBER

    @property
    def step(self) -> float:
        """The UI step: declared, else 1 for integers, else 1/100 of the range (or 0.01 if open)."""
        if self.info.step is not None:
            return float(self.info.step)
        if self.info.type is int:
            return 1.0
        if self.info.lo is not None and self.info.hi is not None and self.info.hi > self.info.lo:
            span = float(self.info.hi - self.info.lo)
            # A round step (1, 2 or 5 × 10^k) near span/100 keeps slider values readable.
            raw = span / 100.0
            exp = math.floor(math.log10(raw))
            for m in (1.0, 2.0, 5.0, 10.0):
                if m * 10**exp >= raw:
                    return m * 10**exp
        return 0.01

    def slider_range(self, value: Any = None) -> tuple[float, float]:
        """The span a slider of this field starts with: the declared range, unless the default (and
        ``value``) sit far below the declared maximum; then a fine range from ``lo`` to a round number
        about ``FINE_SPAN`` times the default's distance from ``lo`` (λ0 = 10 px of 0…500: 0…50), so a
        drag moves it in usable steps. :attr:`full_range` is always the declared one."""
        lo, hi = self.full_range
        typical = max(float(self.info.default) - lo, float(value if value is not None else lo) - lo, self.step)
        fine_hi = lo + _round_up(FINE_SPAN * typical)
        if (fine_hi - lo) * FINE_SPAN > hi - lo:  # not far below: the declared range is fine enough
            return lo, hi
        return lo, fine_hi

    @property
    def full_range(self) -> tuple[float, float]:
        if self.info.lo is None or self.info.hi is None:
            raise ValueError(f"{self.path}: a slider needs both bounds, declared lo={self.info.lo} hi={self.info.hi}")
        return float(self.info.lo), float(self.info.hi)

    @property
    def label(self) -> str:
        """Widget label: the paper's symbol first (that is how the paper's reader knows it), then the name."""
        name = self.info.name
        unit_suffix = "_" + self.info.unit
        if self.info.unit and name.endswith(unit_suffix):
            name = name[: -len(unit_suffix)]  # "lambda0_px" shows as "lambda0 [px]", not "lambda0 px [px]"
        name = name.replace("_", " ")
        unit = f" [{self.info.unit}]" if self.info.unit else ""
        return f"{self.info.symbol} {name}{unit}" if self.info.symbol else f"{name}{unit}"

    @property
    def hint(self) -> str:
        rng = ""
        if self.info.lo is not None or self.info.hi is not None:
            lo = "−∞" if self.info.lo is None else f"{self.info.lo:g}"
            hi = "∞" if self.info.hi is None else f"{self.info.hi:g}"
            rng = f" Range {lo}…{hi}{' ' + self.info.unit if self.info.unit else ''}."
        return f"{self.info.doc}{rng}"


FINE_SPAN = 4.0
"""A fine slider range is about this many times the default's distance from ``lo``, and is used only
where the declared range is more than this many times wider still."""


def _round_up(x: float) -> float:
    """The smallest 1, 2 or 5 × 10^k that is ≥ ``x`` (> 0)."""
    exp = math.floor(math.log10(x))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * 10**exp >= x * (1 - 1e-12):
            return m * 10**exp
    return 10.0 ** (exp + 1)


def fields_of(params_type: type, _prefix: str = "", _groups: tuple[str, ...] = ()) -> list[ParamField]:
    """Every leaf parameter of ``params_type``, depth first, in declaration order."""
    out: list[ParamField] = []
    for info in tparams.describe(params_type):
        path = f"{_prefix}{info.name}"
        if dataclasses.is_dataclass(info.type):
            sub_group = info.group or info.name
            out.extend(fields_of(info.type, f"{path}.", _groups + (sub_group,)))  # type: ignore[arg-type]
            continue
        groups = _groups + ((info.group,) if info.group else ())
        out.append(ParamField(path=path, info=info, group_path=groups))
    return out


def with_symbol(fields: list[ParamField], prefix: str) -> list[ParamField]:
    """The fields whose paper symbol starts with ``prefix`` (``"γ"``: γ0 and γ_lost/γ0), in order."""
    return [f for f in fields if f.info.symbol.startswith(prefix)]


def inside(params_type: type, component: type) -> str | None:
    """The dotted prefix of the first ``component`` dataclass nested in ``params_type`` ("" if it is
    ``params_type`` itself, "feedback." inside ``RGBDParams``), or None if there is none."""
    if params_type is component:
        return ""
    for info in tparams.describe(params_type):
        if dataclasses.is_dataclass(info.type):
            sub = inside(info.type, component)  # type: ignore[arg-type]
            if sub is not None:
                return f"{info.name}.{sub}"
    return None


def get_path(obj: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def coerce(field: ParamField, value: Any) -> Any:
    """A widget's value as the field's declared type (sliders send floats, dropdowns strings)."""
    t = field.info.type
    if field.info.choices is not None:
        return t(value)
    if t is bool:
        return bool(value)
    if t is int:
        return int(round(float(value)))
    if t is float:
        return float(value)
    return value


def with_value(params: Any, field: ParamField, value: Any) -> Any:
    """``params`` with one field replaced; the dataclass's own validation runs (ValueError names it)."""
    return tparams.replace_path(params, field.path, coerce(field, value))


def differences(a: Any, b: Any, fields: list[ParamField]) -> list[tuple[str, Any, Any]]:
    """(path, value in a, value in b) for every leaf that differs — what a compare view lists."""
    return [(f.path, get_path(a, f.path), get_path(b, f.path)) for f in fields if get_path(a, f.path) != get_path(b, f.path)]


def widget_value(field: ParamField, params: Any) -> Any:
    """The current value of ``field`` in the form a widget takes."""
    v = get_path(params, field.path)
    if isinstance(v, enum.Enum):
        return v.value
    return v
