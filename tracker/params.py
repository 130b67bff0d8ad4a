"""Parameters declared once: default, unit, range, step and the paper's symbol live beside the field.

Every tracker component has one frozen dataclass whose fields are made with :func:`param`. The
metadata drives validation (``validate`` in ``__post_init__``), the CLI's ``--params`` JSON, the web
tool's sliders and what a stored run records, so none of them can disagree about a range.

    @dataclass(frozen=True)
    class CTParams:
        learning_rate: float = param(0.85, unit="", lo=0.0, hi=1.0, symbol="λ",
                                     doc="Weight of the old classifier model. Larger: adapts slower.")
        def __post_init__(self) -> None:
            validate(self)
"""

from __future__ import annotations

import dataclasses
import enum
import math
import typing
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, TypeVar


class DataclassInstance(Protocol):
    """What ``dataclasses.fields`` and ``replace`` accept: an instance (or class) of a dataclass."""

    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]


T = TypeVar("T", bound=DataclassInstance)


@dataclass(frozen=True)
class ParamInfo:
    """What a UI or CLI needs to know about one parameter field."""

    name: str
    type: type
    default: Any
    unit: str
    lo: float | None
    hi: float | None
    step: float | None
    symbol: str
    doc: str
    group: str
    choices: tuple[str, ...] | None = None


def param(
    default: Any,
    *,
    doc: str,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    step: float | None = None,
    symbol: str = "",
    group: str = "",
) -> Any:
    """A dataclass field with its unit, inclusive range [lo, hi], UI step and paper symbol."""
    meta = {"unit": unit, "lo": lo, "hi": hi, "step": step, "symbol": symbol, "doc": doc, "group": group}
    if isinstance(default, (dict, list, set)):
        raise TypeError("mutable defaults are not allowed for parameters")
    if dataclasses.is_dataclass(default):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def describe(cls_or_obj: Any) -> list[ParamInfo]:
    """The declared parameters of a params dataclass (nested dataclasses are not flattened)."""
    cls = cls_or_obj if isinstance(cls_or_obj, type) else type(cls_or_obj)
    hints = _field_types(cls)
    out = []
    for f in dataclasses.fields(cls):
        m = f.metadata
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: a parameter needs a default (declare it with param())")
        ftype = hints[f.name]
        choices = tuple(e.value for e in ftype) if isinstance(ftype, type) and issubclass(ftype, enum.Enum) else None
        out.append(
            ParamInfo(
                name=f.name,
                type=ftype,
                default=default,
                unit=m.get("unit", ""),
                lo=m.get("lo"),
                hi=m.get("hi"),
                step=m.get("step"),
                symbol=m.get("symbol", ""),
                doc=m.get("doc", ""),
                group=m.get("group", ""),
                choices=choices,
            )
        )
    return out


def validate(obj: Any) -> None:
    """Check every field against its declared type and range; ValueError names field, expected, got."""
    cls_name = type(obj).__name__
    for info in describe(obj):
        value = getattr(obj, info.name)
        where = f"{cls_name}.{info.name}"
        if dataclasses.is_dataclass(info.type):
            if not isinstance(value, info.type):
                raise ValueError(f"{where}: expected {info.type.__name__}, got {type(value).__name__}")
            continue
        if isinstance(info.type, type) and issubclass(info.type, enum.Enum):
            if not isinstance(value, info.type):
                raise ValueError(f"{where}: expected one of {list(info.choices or ())}, got {value!r}")
            continue
        if info.type is bool:
            if not isinstance(value, bool):
                raise ValueError(f"{where}: expected true/false, got {value!r}")
            continue
        if info.type in (int, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{where}: expected a number, got {value!r}")
            if info.type is int and not float(value).is_integer():
                raise ValueError(f"{where}: expected an integer, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{where}: expected a finite number, got {value!r}")
            if info.lo is not None and value < info.lo:
                raise ValueError(f"{where}: expected >= {info.lo} {info.unit}".rstrip() + f", got {value!r}")
            if info.hi is not None and value > info.hi:
                raise ValueError(f"{where}: expected <= {info.hi} {info.unit}".rstrip() + f", got {value!r}")


def to_dict(obj: Any) -> dict[str, Any]:
    """JSON-ready dict of a params dataclass (nested dataclasses become nested dicts, enums their value)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            v = to_dict(v)
        elif isinstance(v, enum.Enum):
            v = v.value
        out[f.name] = v
    return out


def from_dict(cls: type[T], data: dict[str, Any], *, where: str = "") -> T:
    """Build ``cls`` from a (possibly partial) dict; unknown keys are an error naming the key.

    Missing keys take the declared default, so stored parameter sets stay loadable when a field is
    added later.
    """
    prefix = f"{where}: " if where else ""
    if not isinstance(data, dict):
        raise ValueError(f"{prefix}expected an object for {cls.__name__}, got {type(data).__name__}")
    hints = _field_types(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{prefix}unknown parameter(s) {unknown} for {cls.__name__}; known: {sorted(names)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        ftype = hints[name]
        if isinstance(ftype, type) and dataclasses.is_dataclass(ftype):
            value = from_dict(ftype, value, where=f"{where}.{name}" if where else name)
        elif isinstance(ftype, type) and issubclass(ftype, enum.Enum):
            try:
                value = ftype(value)
            except ValueError:
                raise ValueError(
                    f"{prefix}{cls.__name__}.{name}: expected one of {[e.value for e in ftype]}, got {value!r}"
                ) from None
        elif ftype is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        kwargs[name] = value
    return cls(**kwargs)


def replace_path(obj: T, dotted: str, value: Any) -> T:
    """``dataclasses.replace`` through nested dataclasses: replace_path(p, "ct.learning_rate", 0.9)."""
    head, _, rest = dotted.partition(".")
    if not any(f.name == head for f in dataclasses.fields(obj)):
        raise ValueError(f"{type(obj).__name__} has no parameter {head!r}")
    if rest:
        return dataclasses.replace(obj, **{head: replace_path(getattr(obj, head), rest, value)})
    return dataclasses.replace(obj, **{head: value})
