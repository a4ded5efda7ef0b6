"""Settings as nested frozen dataclasses whose fields say what they admit.

A field is declared next to its default with its range, its unit and whether it may change while
the program runs (``live``)::

    k_xy: float = num(40.0, gt=0.0, unit="N/m", live=True)

That one declaration validates a cfg built directly (`check`, called by each cfg's
``__post_init__``, where the constraints between fields follow it), reads name=value updates from
a query or a command line (`read`), applies them all or none (`apply`), sets fields from
command-line flags (`add_flags`, `from_flags`) and lists the numbers by name (`params`). The
package imports nothing of the project's: the physics core, the control core and the services all
build on it.

Names. A field's path is its dotted place in the nested cfgs (``controller.admittance.k_xy``). An
update may name a field by any dotted tail of its path that no other field's path ends with
(``admittance.k_xy``, ``k_xy``); an alias may stand for a name (``T`` for ``follower.T``). Errors
name a field by its shortest such tail that keeps its section (``admittance.k_xy``), `params` by
its shortest (``k_xy``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Protocol, TypeVar, overload

_SPEC = "cfg.spec"  # the field-metadata key of a field's `Spec`
DIMENSIONLESS = "-"

_Str = TypeVar("_Str", bound=str)
_Vec = TypeVar("_Vec", bound=tuple)


class _Refused(Exception):
    """A value a spec does not admit, and why (turned into a `CfgError` naming the field)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


_NO_VALUE = object()


class CfgError(ValueError):
    """A setting refused: its name, the value given, why, and what the field admits."""

    def __init__(self, name: str, value: object = _NO_VALUE, reason: str = "", spec: Spec | None = None) -> None:
        self.name, self.value, self.reason, self.spec = name, value, reason, spec
        text = name if value is _NO_VALUE else f"{name}={value!r}"
        text += f": {reason}"
        if spec is not None and spec.kind != "choice":  # a choice's reason lists the choices
            text += f"; expected {spec.describe()}"
        super().__init__(text)

    def renamed(self, name: str) -> CfgError:
        return CfgError(name, self.value, self.reason, self.spec)


def _fmt(x: float) -> str:
    text = f"{x:g}"
    return text if float(text) == x else repr(x)


@dataclass(frozen=True)
class Spec:
    """What one field admits. `kind` is float, int, bool, choice, vec (a fixed-length tuple of
    floats, each in the range) or text; a float with `optional` also admits None."""

    kind: str
    unit: str = DIMENSIONLESS
    live: bool = False
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    optional: bool = False
    length: int = 0
    choices: tuple[str, ...] = ()
    enum: type[Enum] | None = None

    def range_text(self) -> str:
        lo = "(-inf" if self.lo is None else ("(" if self.lo_open else "[") + _fmt(self.lo)
        hi = "inf)" if self.hi is None else _fmt(self.hi) + (")" if self.hi_open else "]")
        return f"{lo}, {hi}"

    def describe(self) -> str:
        unit = "" if self.unit == DIMENSIONLESS else f" [{self.unit}]"
        if self.kind == "float":
            return f"a number in {self.range_text()}{unit}" + (", or none" if self.optional else "")
        if self.kind == "int":
            return f"an integer in {self.range_text()}{unit}"
        if self.kind == "vec":
            return f"{self.length} numbers in {self.range_text()}{unit}"
        if self.kind == "choice":
            return f"one of {', '.join(self.choices)}"
        if self.kind == "bool":
            return "true or false"
        return "text"

    def element(self) -> Spec:
        """The spec of one element of a vec."""
        return dataclasses.replace(self, kind="float", length=0)

    def parse(self, value: object) -> Any:
        """`value` (typed, or its text) as this field's type; `_Refused` says why not."""
        if self.kind in ("float", "int"):
            if self.optional and (value is None or (isinstance(value, str) and value.strip().lower() == "none")):
                return None
            return self._number(value)
        if self.kind == "vec":
            items: Sequence[object]
            if isinstance(value, str):
                items = value.split(",")
            elif isinstance(value, Iterable):
                items = list(value)
            else:
                raise _Refused(f"not {self.length} numbers")
            if len(items) != self.length:
                raise _Refused(f"not {self.length} numbers")
            element = self.element()
            out = []
            for i, item in enumerate(items):
                try:
                    out.append(element._number(item))
                except _Refused as r:
                    raise _Refused(f"element {i}: {r.reason}") from None
            return tuple(out)
        if self.kind == "choice":
            if isinstance(value, str) and value in self.choices:
                return self.enum(value) if self.enum is not None else value
            raise _Refused(f"must be one of {', '.join(self.choices)}")
        if self.kind == "bool":
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.strip().lower() in ("true", "false"):
                return value.strip().lower() == "true"
            raise _Refused("not true or false")
        if not isinstance(value, str):
            raise _Refused("not text")
        return value

    def _number(self, value: object) -> float | int:
        if isinstance(value, bool):
            raise _Refused("not a number")
        try:
            number = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise _Refused("not a number") from None
        if not math.isfinite(number):
            raise _Refused("not a finite number")
        out: float | int = number
        if self.kind == "int":
            if number != int(number):
                raise _Refused("must be an integer")
            out = int(number)
        lo, hi = self.lo, self.hi
        if lo is not None and (out <= lo if self.lo_open else out < lo):
            raise _Refused(f"out of range, must be {'>' if self.lo_open else '>='} {_fmt(lo)}")
        if hi is not None and (out >= hi if self.hi_open else out > hi):
            raise _Refused(f"out of range, must be {'<' if self.hi_open else '<='} {_fmt(hi)}")
        return out


def _bounds(ge: float | None, gt: float | None, le: float | None, lt: float | None) -> dict[str, Any]:
    if ge is not None and gt is not None or le is not None and lt is not None:
        raise TypeError("give one lower bound (ge or gt) and one upper bound (le or lt)")
    return {"lo": gt if gt is not None else ge, "lo_open": gt is not None,
            "hi": lt if lt is not None else le, "hi_open": lt is not None}


def _field(default: Any, spec: Spec) -> Any:
    try:
        spec.parse(default)
    except _Refused as r:
        raise TypeError(f"default {default!r}: {r.reason}; expected {spec.describe()}") from None
    return field(default=default, metadata={_SPEC: spec})


@overload
def num(default: float, *, unit: str, live: bool = False, ge: float | None = None, gt: float | None = None,
        le: float | None = None, lt: float | None = None) -> float: ...
@overload
def num(default: None, *, unit: str, live: bool = False, ge: float | None = None, gt: float | None = None,
        le: float | None = None, lt: float | None = None) -> float | None: ...
def num(default: float | None, *, unit: str, live: bool = False, ge: float | None = None, gt: float | None = None,
        le: float | None = None, lt: float | None = None) -> Any:
    """A float field in a range (``ge``/``gt`` below, ``le``/``lt`` above); a None default makes
    it optional (None admitted)."""
    return _field(default, Spec("float", unit, live, optional=default is None, **_bounds(ge, gt, le, lt)))


def integer(default: int, *, unit: str, live: bool = False, ge: int | None = None, gt: int | None = None,
            le: int | None = None, lt: int | None = None) -> int:
    """An int field in a range."""
    return _field(default, Spec("int", unit, live, **_bounds(ge, gt, le, lt)))


def vec(default: _Vec, *, unit: str, live: bool = False, ge: float | None = None, gt: float | None = None,
        le: float | None = None, lt: float | None = None) -> _Vec:
    """A tuple of floats of the default's length, each in the range; `unit` may list one unit per
    element (``"s, -"``)."""
    return _field(default, Spec("vec", unit, live, length=len(default), **_bounds(ge, gt, le, lt)))


def choice(default: _Str, choices: Iterable[str] | None = None, *, live: bool = False) -> _Str:
    """One of `choices`; with an `Enum` member as the default, one of its enum's members (given
    as the member or its value)."""
    if isinstance(default, Enum):
        spec = Spec("choice", live=live, choices=tuple(str(m.value) for m in type(default)), enum=type(default))
    elif choices is not None:
        spec = Spec("choice", live=live, choices=tuple(choices))
    else:
        raise TypeError("choice: give the choices, or an Enum member as the default")
    return _field(default, spec)


def flag(default: bool, *, live: bool = False) -> bool:
    """A bool field (text: true or false)."""
    return _field(default, Spec("bool", live=live))


def text(default: str, *, live: bool = False) -> str:
    """A free text field."""
    return _field(default, Spec("text", live=live))


def spec_of(f: dataclasses.Field) -> Spec | None:
    """The spec a field was declared with, or None for a nested cfg."""
    return f.metadata.get(_SPEC)


def check(cfg: object) -> None:
    """Validate every field of `cfg` against its spec (from ``__post_init__``): CfgError naming
    the field. A value given as text or of a wider type is stored as the field's type (``"40"``
    and ``40`` as ``40.0``, a list as a tuple, an enum's value as its member). Every field of a
    cfg is declared with a spec or holds a nested cfg, so that none escapes validation."""
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        spec = spec_of(f)
        value = getattr(cfg, f.name)
        if spec is None:
            if not dataclasses.is_dataclass(value):
                raise TypeError(f"{type(cfg).__name__}.{f.name}: a field needs a spec (num, integer, vec, ...)")
            continue
        try:
            parsed = spec.parse(value)
        except _Refused as r:
            raise CfgError(f.name, value, r.reason, spec) from None
        if parsed is not value and (type(parsed) is not type(value) or parsed != value):
            object.__setattr__(cfg, f.name, parsed)


@dataclass(frozen=True)
class Leaf:
    """One field of a nested cfg: its dotted path, spec and current value."""

    path: str
    spec: Spec
    value: Any


def leaves(cfg: object, prefix: str = "") -> list[Leaf]:
    """Every field with a spec in `cfg` and its nested cfgs, in declaration order."""
    out: list[Leaf] = []
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        value = getattr(cfg, f.name)
        spec = spec_of(f)
        if spec is not None:
            out.append(Leaf(prefix + f.name, spec, value))
        elif dataclasses.is_dataclass(value):
            out.extend(leaves(value, f"{prefix}{f.name}."))
    return out


class _Names:
    """Resolves update names to paths and names paths in errors, for one cfg's fields."""

    def __init__(self, cfg: object, aliases: Mapping[str, str] | None = None) -> None:
        self.leaves = {leaf.path: leaf for leaf in leaves(cfg)}
        self._parts = [tuple(p.split(".")) for p in self.leaves]
        self.aliases = dict(aliases or {})

    def _tail(self, path: str, least: int) -> str:
        parts = tuple(path.split("."))
        for n in range(min(least, len(parts)), len(parts) + 1):
            if sum(1 for q in self._parts if q[-n:] == parts[-n:]) == 1:
                return ".".join(parts[-n:])
        return path

    def shown(self, path: str) -> str:
        """How errors name the field at `path`: its shortest unique tail that keeps its section."""
        return self._tail(path, 2)

    def short(self, path: str) -> str:
        """The shortest name that `resolve` maps to `path`."""
        return self._tail(path, 1)

    def resolve(self, name: str) -> str:
        parts = tuple(self.aliases.get(name, name).split("."))
        matches = [".".join(q) for q in self._parts if q[-len(parts):] == parts]
        if not matches:
            raise CfgError(name, reason="unknown parameter")
        if len(matches) > 1:
            raise CfgError(name, reason=f"ambiguous, use one of {', '.join(self.shown(m) for m in matches)}")
        return matches[0]


def resolve(cfg: object, name: str, aliases: Mapping[str, str] | None = None) -> Leaf:
    """The field that the update name `name` stands for in `cfg` (as `read` resolves it);
    CfgError when it names no field or more than one."""
    names = _Names(cfg, aliases)
    return names.leaves[names.resolve(name)]


def read(cfg: object, updates: Mapping[str, object], aliases: Mapping[str, str] | None = None) -> dict[str, Any]:
    """`updates` ({name: value}, values typed or as text) as {path: typed value} for `apply`.

    CfgError names the field (dotted) and says why: an unknown or ambiguous name, a value of the
    wrong kind or out of range (with the field's range and unit).
    """
    names = _Names(cfg, aliases)
    out: dict[str, Any] = {}
    for name, value in updates.items():
        path = names.resolve(name)
        spec = names.leaves[path].spec
        try:
            out[path] = spec.parse(value)
        except _Refused as r:
            raise CfgError(names.shown(path), value, r.reason, spec) from None
    return out


_C = TypeVar("_C")


def apply(cfg: _C, changes: Mapping[str, object], *, startup: bool) -> _C:
    """A copy of `cfg` with `changes` ({path: value}, from `read`) applied; `cfg` is untouched.

    All or none: CfgError (or the ValueError of a constraint between fields) naming the dotted
    field. Unless `startup`, a field that is not live is refused.
    """
    names = _Names(cfg)
    for path in changes:
        if path not in names.leaves:
            raise CfgError(path, reason="unknown parameter")
        if not (startup or names.leaves[path].spec.live):
            raise CfgError(names.shown(path), reason="takes effect only at start-up, not while running")
    return _rebuild(cfg, "", dict(changes), names)


def _rebuild(obj: Any, prefix: str, changes: dict[str, object], names: _Names) -> Any:
    direct: dict[str, object] = {}
    nested: dict[str, dict[str, object]] = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in nested.items():
        direct[head] = _rebuild(getattr(obj, head), f"{prefix}{head}.", sub, names)
    try:
        return dataclasses.replace(obj, **direct)
    except CfgError as e:
        raise e.renamed(names.shown(prefix + e.name)) from None
    except ValueError as e:
        raise ValueError(f"{prefix.rstrip('.') or type(obj).__name__}: {e}") from None


def check_live(old: object, new: object) -> None:
    """Raise CfgError naming the first field that is not live and that `new` changes."""
    names = _Names(old)
    for a, b in zip(leaves(old), leaves(new), strict=True):
        if not a.spec.live and a.value != b.value:
            raise CfgError(names.shown(a.path), reason="takes effect only at start-up, not while running")


def params(cfg: object, aliases: Mapping[str, str] | None = None) -> dict[str, float]:
    """Every number of `cfg` (None is no number) by the shortest name `read` takes, and each alias."""
    names = _Names(cfg, aliases)
    out = {names.short(leaf.path): float(leaf.value) for leaf in names.leaves.values()
           if leaf.spec.kind in ("float", "int") and leaf.value is not None}
    for alias in names.aliases:
        value = names.leaves[names.resolve(alias)].value
        if value is not None:
            out[alias] = float(value)
    return out


# ------------------------------------------------------------------------- command-line flags


@dataclass(frozen=True)
class Flag:
    """A command-line flag that sets one field (`path`, named as `read` takes it). With `every`,
    one number sets each element of a vec field."""

    name: str  # "--beam-mass"
    path: str
    help: str = ""
    every: bool = False
    metavar: str | None = None

    @property
    def dest(self) -> str:
        return self.name.lstrip("-").replace("-", "_")


class _ArgumentAdder(Protocol):
    def add_argument(self, *args: Any, **kwargs: Any) -> Any: ...


def _flag_leaf(names: _Names, fl: Flag) -> tuple[Leaf, Spec]:
    leaf = names.leaves[names.resolve(fl.path)]
    return leaf, leaf.spec.element() if fl.every else leaf.spec


def add_flags(parser: _ArgumentAdder, cfg: object, flags: Iterable[Flag]) -> None:
    """Add each flag to `parser` with the field's value in `cfg` as its default; the help gives
    the field's unit and range."""
    names = _Names(cfg)
    for fl in flags:
        if fl.help == argparse.SUPPRESS:
            parser.add_argument(fl.name, default=names.leaves[names.resolve(fl.path)].value, help=fl.help)
            continue
        leaf, spec = _flag_leaf(names, fl)
        default = leaf.value[0] if fl.every else leaf.value
        help_text = f"{fl.help}: {spec.describe()}" if fl.help else spec.describe()
        parser.add_argument(fl.name, default=default, metavar=fl.metavar, help=help_text.replace("%", "%%"))


def from_flags(cfg: _C, args: argparse.Namespace, flags: Iterable[Flag], *, startup: bool = True) -> _C:
    """`cfg` with the flags' values (`add_flags`) applied, all or none. A refused value raises
    ValueError naming the flag, the value as given, the field, its range and unit."""
    names = _Names(cfg)
    updates: dict[str, object] = {}
    for fl in flags:
        leaf, spec = _flag_leaf(names, fl)
        given = getattr(args, fl.dest)
        try:
            value = spec.parse(given)
        except _Refused as r:
            about = f"each element of {names.shown(leaf.path)}" if fl.every else names.shown(leaf.path)
            raise ValueError(f"{fl.name} {given}: {r.reason}; {about} is {spec.describe()}") from None
        updates[leaf.path] = (value,) * leaf.spec.length if fl.every else value
    return apply(cfg, updates, startup=startup)
