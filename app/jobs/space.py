"""Parameter points for ``sweep`` and ``tune``: dotted parameter paths, grids, and search ranges, all read
from the ``tracker.params.param()`` declarations (nothing here re-declares a range or a default).

A path names a leaf of a tracker's params dataclass, e.g. ``feedback.lambda1_px`` or
``ct_kalman.ct.search_radius_px`` for ``rgbd``; a unique dotted suffix is accepted too
(``lambda1_px``, ``ct.search_radius_px``). A *point* is ``{path: value}`` laid over a base set.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tracker import registry
from tracker.params import ParamInfo, describe, to_dict

# A range whose bounds are both positive and two decades or more apart is searched on a log scale
# (a multiplier in 0.01..100 is as likely to want 0.1 as 10).
LOG_SCALE_DECADES = 2.0


def leaves(params_type: type, prefix: str = "") -> dict[str, ParamInfo]:
    """Every scalar parameter of a params dataclass by dotted path (nested dataclasses walked)."""
    out: dict[str, ParamInfo] = {}
    for info in describe(params_type):
        path = prefix + info.name
        if dataclasses.is_dataclass(info.type):
            out.update(leaves(info.type, path + "."))
        else:
            out[path] = info
    return out


def resolve_path(tracker: str, name: str) -> tuple[str, ParamInfo]:
    """The full dotted path and declaration that ``name`` denotes for ``tracker`` (ValueError otherwise)."""
    known = leaves(registry.get(tracker).params_type)
    if name in known:
        return name, known[name]
    matches = [p for p in known if p.endswith("." + name)]
    if len(matches) == 1:
        return matches[0], known[matches[0]]
    if matches:
        raise ValueError(f"{tracker}: parameter {name!r} is ambiguous: {', '.join(matches)}")
    leaf = name.rsplit(".", 1)[-1]
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.5) or [
        p for p in known if difflib.get_close_matches(leaf, [p.rsplit(".", 1)[-1]], cutoff=0.6)][:3]
    hint = f"; did you mean {' or '.join(close)}?" if close else "; `ctrack tune --list-params` lists them"
    raise ValueError(f"{tracker} has no parameter {name!r}{hint}")


def parse_value(path: str, info: ParamInfo, text: str) -> Any:
    """One value for ``path`` from its text, checked against the declared type and range."""
    text = text.strip()
    t = info.type
    try:
        if t is bool:
            if text.lower() not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
                raise ValueError
            value: Any = text.lower() in ("true", "1", "yes", "on")
        elif isinstance(t, type) and issubclass(t, enum.Enum):
            value = t(text).value
        elif t is int:
            value = int(text)
        elif t is float:
            value = float(text)
            if not math.isfinite(value):
                raise ValueError
        else:
            raise ValueError
    except ValueError:
        kind = (f"one of {list(info.choices or ())}" if info.choices else
                "true/false" if t is bool else f"a{'n integer' if t is int else ' number'}")
        raise ValueError(f"{path}: expected {kind}, got {text!r}") from None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        unit = f" {info.unit}" if info.unit else ""
        if info.lo is not None and value < info.lo or info.hi is not None and value > info.hi:
            raise ValueError(f"{path}: {value:g}{unit} is outside its declared range [{info.lo:g}, {info.hi:g}]{unit}")
    return value


def parse_grid(tracker: str, items: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``--grid PATH=V1,V2,...`` options as (full path, values) axes; repeated paths are refused."""
    axes: list[tuple[str, list[Any]]] = []
    for item in items:
        name, sep, values = item.partition("=")
        if not sep or not name.strip() or not values.strip():
            raise ValueError(f"--grid: expected PATH=V1,V2,..., got {item!r}")
        path, info = resolve_path(tracker, name.strip())
        if any(p == path for p, _ in axes):
            raise ValueError(f"--grid: {path} given twice")
        parsed = [parse_value(path, info, v) for v in values.split(",") if v.strip()]
        if len(set(map(repr, parsed))) != len(parsed):
            raise ValueError(f"--grid: {path} lists a value twice")
        axes.append((path, parsed))
    return axes


def grid_points(axes: Sequence[tuple[str, Sequence[Any]]]) -> list[dict[str, Any]]:
    """The Cartesian product of the axes, the first axis varying slowest (no axes: one empty point)."""
    paths = [p for p, _ in axes]
    return [dict(zip(paths, combo)) for combo in itertools.product(*(v for _, v in axes))]


def apply_point(tracker: str, base: Mapping[str, Any], point: Mapping[str, Any]) -> dict[str, Any]:
    """The complete parameter dict of ``point`` over ``base``; invalid combinations raise ValueError
    (the dataclasses' own checks, e.g. λ0 < λ1), naming the point."""
    merged = _deep_copy(base)
    for path, value in point.items():
        node = merged
        *heads, leaf = path.split(".")
        for h in heads:
            node = node[h]
        node[leaf] = value
    spec = registry.get(tracker)
    try:
        return to_dict(spec.params_from_dict(merged))
    except ValueError as err:
        raise ValueError(f"{format_point(point)}: {err}") from None


def _deep_copy(d: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in d.items()}


def format_point(point: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={format_value(v)}" for k, v in point.items()) or "(base parameters)"


def format_value(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


@dataclass(frozen=True)
class Dimension:
    """One searched parameter: its path and declaration, and how it is sampled."""

    path: str
    info: ParamInfo

    @property
    def log(self) -> bool:
        lo, hi = self.info.lo, self.info.hi
        return (self.info.type in (int, float) and lo is not None and hi is not None and lo > 0
                and math.log10(hi / lo) >= LOG_SCALE_DECADES)

    def describe(self) -> str:
        i = self.info
        if i.choices is not None or i.type is bool:
            return f"{self.path} ∈ {list(i.choices) if i.choices else [False, True]}"
        unit = f" {i.unit}" if i.unit else ""
        scale = ", log scale" if self.log else (f", step {i.step:g}" if i.step else "")
        return f"{self.path} ∈ [{i.lo:g}, {i.hi:g}]{unit}{scale}" + (f" ({i.symbol})" if i.symbol else "")

    def distribution(self) -> Any:
        """The optuna distribution of this dimension, from the declaration."""
        import optuna.distributions as d

        i = self.info
        if i.type is bool:
            return d.CategoricalDistribution([False, True])
        if i.choices is not None:
            return d.CategoricalDistribution(list(i.choices))
        if i.lo is None or i.hi is None:
            raise ValueError(f"{self.path}: declared without a range (lo/hi); it cannot be searched")
        if i.type is int:
            return d.IntDistribution(int(i.lo), int(i.hi), log=self.log)
        step = None if self.log or not i.step else float(i.step)
        if step is not None and not float((i.hi - i.lo) / step).is_integer():
            step = None  # optuna needs the range to be a whole number of steps
        return d.FloatDistribution(float(i.lo), float(i.hi), log=self.log, step=step)


def search_space(tracker: str, names: Sequence[str]) -> list[Dimension]:
    dims: list[Dimension] = []
    for name in names:
        path, info = resolve_path(tracker, name.strip())
        if any(d.path == path for d in dims):
            raise ValueError(f"--params: {path} given twice")
        dims.append(Dimension(path, info))
    for dim in dims:
        dim.distribution()  # refuses an unbounded parameter up front
    return dims
