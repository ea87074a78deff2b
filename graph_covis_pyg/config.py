"""The typed config base: named presets, strict dict round trips, dotted overrides, config files.

Every config of the package (:class:`~graph_covis_pyg.models.config.FeatureConfig`,
:class:`~graph_covis_pyg.models.config.LossConfig`, the two model configs and
:class:`~graph_covis_pyg.training.TrainConfig`) is a dataclass built on :class:`Config`:

- ``Cls.preset(name)`` (or ``Cls.from_preset(name)``): a named preset (``"cpu"``, ``"paper"``,
  ``"lite0"``).
- ``cfg.to_dict()`` / ``Cls.from_dict(d)``: a plain nested ``dict`` and back,
  ``Cls.from_dict(cfg.to_dict()) == cfg``; missing keys take their defaults; unknown keys and
  values of the wrong type raise ``ValueError`` naming the dotted key (``feature.colour``).
- ``cfg.override({"feature.num_columns": 64})``: a copy with dotted keys changed (checked the
  same way).
- Ranges: every number field is checked against the class's :attr:`Config.ranges` (a
  :class:`Range` per field name), and every float must be finite; the error names the dotted key
  (``model.num_layers: must be >= 1, got -3``). This is the one place where values are checked
  field by field; a config's ``__post_init__`` checks only how fields combine.

Config files (:func:`load_config_file`) are TOML (``.toml``, read with the standard library's
``tomllib``, Python 3.11 or later, else the ``tomli`` package) or JSON (any other suffix);
:func:`to_toml` writes the TOML form.
"""
from __future__ import annotations

import dataclasses
import json
import math
import types
import typing
from pathlib import Path
from typing import Any, ClassVar, Mapping, TypeVar

__all__ = ["Config", "Range", "PRESETS", "merge_nested", "nest_dotted", "parse_value", "load_config_file", "to_toml"]

#: The named presets every config has.
PRESETS = ("paper", "cpu", "lite0")
C = TypeVar("C", bound="Config")


@dataclasses.dataclass(frozen=True)
class Range:
    """The allowed values of a number field: ``low <= x <= high`` (``<`` with ``low_open`` /
    ``high_open``); ``None``: no bound. NaN is never in a range."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def problem(self, value: float) -> str | None:
        """Why ``value`` is outside the range (``"must be >= 1"``), or ``None`` when it is inside."""
        ok = value == value  # not NaN
        if self.low is not None:
            ok = ok and (value > self.low if self.low_open else value >= self.low)
        if self.high is not None:
            ok = ok and (value < self.high if self.high_open else value <= self.high)
        if ok:
            return None
        lo = None if self.low is None else f"{'>' if self.low_open else '>='} {self.low:g}"
        hi = None if self.high is None else f"{'<' if self.high_open else '<='} {self.high:g}"
        return "must be " + " and ".join(b for b in (lo, hi) if b)


#: Common ranges.
AT_LEAST_0 = Range(0)
AT_LEAST_1 = Range(1)
POSITIVE = Range(0, low_open=True)
UNIT = Range(0, 1)  # [0, 1]
DROPOUT = Range(0, 1, high_open=True)  # [0, 1)


class Config:
    """Base of the package's typed configs (mix into a ``@dataclass``).

    Subclasses give ``_preset(name)`` for the names in :attr:`presets` and :attr:`ranges`.
    Subclasses that define ``__post_init__`` call ``super().__post_init__()`` first.
    """

    #: the preset names ``preset`` accepts
    presets: ClassVar[tuple[str, ...]] = PRESETS
    #: the allowed values of number fields (list fields: of each element), by field name
    ranges: ClassVar[Mapping[str, Range]] = {}

    def __post_init__(self) -> None:
        """Check every field against :attr:`ranges` (and floats for finiteness), naming the
        field ``ClassName.field`` (:meth:`from_dict` names it by its dotted key before this)."""
        _check_ranges(type(self), {f: getattr(self, f) for f in self.field_names()}, type(self).__name__)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested ``dict`` (JSON-serialisable)."""
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls: type[C], d: Mapping[str, Any], *, where: str | None = None) -> C:
        """Inverse of :meth:`to_dict`; missing keys take their defaults.

        Args:
            d: the (nested) dict.
            where: the dotted name of this config in error messages (default: the class name).

        Raises:
            ValueError: on unknown keys or values of the wrong type, naming the dotted key.
        """
        where = cls.__name__ if where is None else where
        return cls(**_check(cls, d, where, partial=False))

    @classmethod
    def checked_overrides(cls, d: Mapping[str, Any], *, where: str | None = None) -> dict[str, Any]:
        """``d`` as a (partial, nested) override of this config: keys checked, values coerced to
        the field types (``int`` to ``float`` where a float is asked for), nothing filled in.

        Raises:
            ValueError: on unknown keys or values of the wrong type, naming the dotted key.
        """
        return _check(cls, d, cls.__name__ if where is None else where, partial=True)

    def override(self: C, changes: Mapping[str, Any], *, where: str | None = None) -> C:
        """A copy with ``changes`` applied: dotted keys (``{"feature.num_columns": 64}``) or
        nested dicts (``{"feature": {"num_columns": 64}}``); nested configs are merged key by key.

        Raises:
            ValueError: on unknown keys or values of the wrong type, naming the dotted key, or
                an invalid result (the config's own checks).
        """
        where = type(self).__name__ if where is None else where
        over = type(self).checked_overrides(nest_dotted(changes), where=where)
        return type(self).from_dict(merge_nested(self.to_dict(), over), where=where)

    @classmethod
    def from_preset(cls: type[C], name: str) -> C:
        """The named preset (one of :attr:`presets`)."""
        if name not in cls.presets:
            raise ValueError(f"{cls.__name__}.preset: unknown preset {name!r}; choose from {cls.presets}")
        return cls._preset(name)  # type: ignore[attr-defined]

    @classmethod
    def preset(cls: type[C], name: str) -> C:
        """The named preset (one of :data:`PRESETS`); the same as :meth:`from_preset`."""
        return cls.from_preset(name)

    @classmethod
    def field_names(cls) -> list[str]:
        """The config's keys, in declaration order."""
        return [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]


def _check(cls: type[Config], d: Any, where: str, *, partial: bool) -> dict[str, Any]:
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: expected a table of {cls.__name__} keys, got {d!r}")
    hints = typing.get_type_hints(cls)
    names = cls.field_names()
    out: dict[str, Any] = {}
    for key, value in d.items():
        if key not in names:
            raise ValueError(f"{where}.{key}: unknown key; {cls.__name__} has {', '.join(names)}")
        out[key] = _coerce(f"{where}.{key}", hints[key], value, partial=partial)
    _check_ranges(cls, out, where)
    return out


def _check_ranges(cls: type[Config], values: Mapping[str, Any], where: str) -> None:
    """Refuse a non-finite float or a number outside ``cls.ranges`` among ``values`` (field
    name -> value; lists element by element), naming the dotted key ``where.field``."""
    for key, value in values.items():
        items = list(enumerate(value)) if isinstance(value, list) else [(None, value)]
        rng = cls.ranges.get(key)
        for i, v in items:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            name = f"{where}.{key}" + ("" if i is None else f"[{i}]")
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number, got {v}")
            why = rng.problem(v) if rng is not None else None
            if why is not None:
                raise ValueError(f"{name}: {why}, got {v}")


def _coerce(name: str, hint: Any, value: Any, *, partial: bool = False) -> Any:
    """``value`` checked against the type ``hint`` (``name``: its dotted key, for errors)."""
    if isinstance(hint, type) and issubclass(hint, Config):
        if isinstance(value, hint):
            return value.to_dict() if partial else value
        return _check(hint, value, name, partial=True) if partial else hint.from_dict(value, where=name)
    if hint is Any:
        return value
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        if len(inner) == 1:
            return _coerce(name, inner[0], value, partial=partial)
        raise TypeError(f"{name}: unsupported type {hint}")  # not used by any config
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{name}: expected a list, got {value!r}")
        (item,) = args or (Any,)
        return [_coerce(f"{name}[{i}]", item, v) for i, v in enumerate(value)]
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{name}: expected a table, got {value!r}")
        return dict(value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, hint) or (hint in (int, float) and isinstance(value, bool)):
        raise ValueError(f"{name}: expected {hint.__name__}, got {value!r}")
    return value


def merge_nested(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``over``, nested dicts merged key by key (neither is modified)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = merge_nested(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), Mapping) else v
    return out


def nest_dotted(changes: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1, "a": {"c": 2}}`` -> ``{"a": {"b": 1, "c": 2}}`` (later keys win)."""
    out: dict[str, Any] = {}
    for key, value in changes.items():
        parts = key.split(".")
        if not all(parts):
            raise ValueError(f"{key}: not a dotted key (empty part)")
        nested: Any = value
        for p in reversed(parts[1:]):
            nested = {p: nested}
        out = merge_nested(out, {parts[0]: nested})
    return out


def parse_value(text: str) -> Any:
    """A command-line value: JSON where it parses (``3e-4``, ``true``, ``[4, 5]``, ``null``,
    ``"text"``), else the text itself (``resnet34``)."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def load_config_file(path: str | Path) -> dict[str, Any]:
    """A config file as a nested dict: TOML for ``.toml``, JSON otherwise.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not valid TOML/JSON, or not a table at the top (the message names the file).
    """
    path = Path(path)
    text = path.read_text()
    if path.suffix.lower() == ".toml":
        try:
            import tomllib
        except ImportError:  # Python 3.10
            try:
                import tomli as tomllib  # type: ignore[no-redef]
            except ImportError:
                raise ValueError(f"{path}: reading TOML needs Python 3.11 or `pip install tomli`; "
                                 "or write the same tables as JSON") from None
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML ({exc})") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a table (JSON object) at the top, got {type(data).__name__}")
    return data


def to_toml(tables: Mapping[str, Mapping[str, Any]], header: str = "") -> str:
    """TOML text of ``{table: {key: value or sub-table}}`` (what :func:`load_config_file` reads back).

    ``None`` values have no TOML form: they are written as comments (``# key: unset``), and a
    missing key reads back as its default. ``header``: comment lines put first.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]

    def table(name: str, d: Mapping[str, Any]) -> None:
        if lines:
            lines.append("")
        lines.append(f"[{name}]")
        subs = []
        for k, v in d.items():
            if isinstance(v, Mapping):
                subs.append((k, v))
            elif v is None:
                lines.append(f"# {k}: unset")
            else:
                lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs:
            table(f"{name}.{_toml_key(k)}", v)

    for name, d in tables.items():
        table(_toml_key(name), d)
    return "\n".join(lines) + "\n"


def _toml_key(key: str) -> str:
    return key if key and all(c.isalnum() or c in "_-" for c in key) else json.dumps(key)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ValueError(f"no TOML form for {v!r}")
