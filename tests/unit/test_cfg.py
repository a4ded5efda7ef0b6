"""The one configuration mechanism (`cfg`), and every field of every Cfg walked through it.

The cfgs are discovered by walking the nested dataclasses from the top-level ones (the carrying
controller's and its service's, the simulator service's, which holds the simulator's, the web
UI's, and those of `cocarry up`, `record`, `replay`, `watch` and `report`), so a field added to any
of them is checked here without being listed.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass, field
from enum import StrEnum

import pytest
from hypothesis import given
from hypothesis import strategies as st

from cfg import (
    CfgError,
    Leaf,
    Spec,
    apply,
    check,
    check_live,
    choice,
    flag,
    integer,
    leaves,
    num,
    params,
    read,
    text,
    vec,
)
from control.carry import CarryCfg
from services.controller import ControllerServiceCfg
from services.launcher import UpCfg
from services.simulator import SimServiceCfg
from tools.experiment import ExperimentCfg
from tools.lead import LeadCfg
from tools.profiles import ProfileOpts
from tools.record import RecordCfg, ReplayCfg
from tools.report import ReportCfg
from tools.sweep.cli import SweepCfg
from tools.sweep.spec import TrialCfg
from tools.watch import WatchCfg
from web_ui.app import UiCfg

TOP = {"carry": CarryCfg(), "sim_service": SimServiceCfg(), "ui": UiCfg(), "up": UpCfg(), "record": RecordCfg(),
       "replay": ReplayCfg(), "watch": WatchCfg(), "report": ReportCfg(), "lead": LeadCfg(), "profile": ProfileOpts(),
       "experiment": ExperimentCfg(), "controller_service": ControllerServiceCfg(), "sweep": SweepCfg(),
       "sweep_trial": TrialCfg()}
CASES = [pytest.param(top, leaf, id=f"{name}:{leaf.path}") for name, top in TOP.items() for leaf in leaves(top)]
# the modules that define the project's Cfgs built on the mechanism
CFG_MODULES = ("control.config", "control.walk_config", "control.carry", "control.safety", "sim.config",
               "services.simulator", "web_ui.app", "services.launcher", "tools.record", "tools.watch", "tools.report",
               "tools.lead", "tools.experiment", "services.controller", "tools.sweep.cli", "tools.sweep.spec")


def cfg_classes(obj: object) -> set[type]:
    out = {type(obj)}
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out |= cfg_classes(value)
    return out


def test_every_cfg_class_of_the_cores_and_services_is_reached_from_a_top_level_cfg():
    reached = set().union(*(cfg_classes(top) for top in TOP.values()))
    defined = {
        obj
        for module in CFG_MODULES
        for obj in vars(importlib.import_module(module)).values()
        if isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__name__.endswith("Cfg")
        and obj.__module__ == module
    }
    assert defined <= reached, f"not reached from {', '.join(TOP)}: {defined - reached}"


def outside(spec: Spec) -> list[tuple[float, str]]:
    """(a value just outside each bound, the words that name that bound)."""
    out = []
    step = 1 if spec.kind == "int" else None
    if spec.lo is not None:
        lo = spec.lo if spec.lo_open else (spec.lo - 1 if step else math.nextafter(spec.lo, -math.inf))
        out.append((lo, f"must be {'>' if spec.lo_open else '>='}"))
    if spec.hi is not None:
        hi = spec.hi if spec.hi_open else (spec.hi + 1 if step else math.nextafter(spec.hi, math.inf))
        out.append((hi, f"must be {'<' if spec.hi_open else '<='}"))
    return out


def inside(spec: Spec) -> list[float]:
    """A value just inside each bound."""
    out = []
    for bound, is_open, toward in ((spec.lo, spec.lo_open, math.inf), (spec.hi, spec.hi_open, -math.inf)):
        if bound is not None:
            if spec.kind == "int":
                out.append(bound + (1 if toward > 0 else -1) if is_open else bound)
            else:
                out.append(math.nextafter(bound, toward) if is_open else bound)
    return out


def as_value(spec: Spec, x: float) -> object:
    return (x,) * spec.length if spec.kind == "vec" else x


def assert_names_the_field(e: CfgError, path: str) -> None:
    """The error names the field by a dotted tail of its path (its section kept)."""
    assert path.endswith(e.name) and ("." in e.name or "." not in path), (e.name, path)
    assert str(e).startswith(e.name)


@pytest.mark.parametrize(("top", "leaf"), CASES)
def test_every_field_has_a_unit_and_its_default_in_range(top, leaf: Leaf):
    assert leaf.spec.unit, leaf.path
    assert leaf.spec.parse(leaf.value) == leaf.value  # admitted as it is
    assert apply(top, read(top, {leaf.path: leaf.value}), startup=True) == top


@pytest.mark.parametrize(("top", "leaf"), CASES)
def test_every_bound_refuses_a_value_just_outside_and_admits_one_just_inside(top, leaf: Leaf):
    spec = leaf.spec
    for x, words in outside(spec):
        with pytest.raises(CfgError) as info:
            read(top, {leaf.path: as_value(spec, x)})
        assert_names_the_field(info.value, leaf.path)
        assert words in str(info.value) and spec.range_text() in str(info.value)
        if spec.unit != "-":
            assert f"[{spec.unit}]" in str(info.value)
        with pytest.raises(CfgError):  # refused by the cfg itself too, however it is built
            apply(top, {leaf.path: as_value(spec, x)}, startup=True)
    for x in inside(spec):
        assert read(top, {leaf.path: as_value(spec, x)}) == {leaf.path: spec.parse(as_value(spec, x))}


@pytest.mark.parametrize(("top", "leaf"), CASES)
def test_fields_that_are_not_live_are_refused_at_run_time(top, leaf: Leaf):
    update = read(top, {leaf.path: leaf.value})
    if leaf.spec.live:
        assert apply(top, update, startup=False) == top
    else:
        with pytest.raises(CfgError, match="only at start-up") as info:
            apply(top, update, startup=False)
        assert_names_the_field(info.value, leaf.path)


@pytest.mark.parametrize(("top", "leaf"), [c for c in CASES if c.values[1].spec.kind in ("float", "int", "vec")])
def test_text_and_non_finite_values_are_read_or_refused_by_name(top, leaf: Leaf):
    spec = leaf.spec
    value = ",".join(str(v) for v in leaf.value) if spec.kind == "vec" else str(leaf.value)
    assert read(top, {leaf.path: value}) == {leaf.path: leaf.value}
    for bad in ("abc", "nan", "inf"):
        with pytest.raises(CfgError, match="not a number|not a finite number|not 3 numbers|not 2 numbers") as info:
            read(top, {leaf.path: as_value(spec, bad) if spec.kind == "vec" else bad})
        assert_names_the_field(info.value, leaf.path)


# -------------------------------------------------------------------------- the mechanism


class Colour(StrEnum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class InnerCfg:
    gain: float = num(1.0, gt=0.0, le=10.0, unit="1/s", live=True)
    height: float | None = num(None, ge=0.5, le=1.0, unit="m")
    colour: Colour = choice(Colour.RED, live=True)
    shape: str = choice("round", ("round", "square"))
    on: bool = flag(True, live=True)
    size: tuple[float, float] = vec((1.0, 2.0), ge=0.0, lt=5.0, unit="m")
    count: int = integer(3, ge=1, le=9, unit="-")
    label: str = text("a")

    def __post_init__(self) -> None:
        check(self)
        if self.count > 5 and self.gain > 5.0:
            raise CfgError("count", self.count, f"must be <= 5 when gain={self.gain!r} > 5")


@dataclass(frozen=True)
class OuterCfg:
    first: InnerCfg = field(default_factory=InnerCfg)
    second: InnerCfg = field(default_factory=InnerCfg)
    rate: float = num(5.0, gt=0.0, unit="Hz")

    def __post_init__(self) -> None:
        check(self)


def test_each_kind_reads_its_text():
    cfg = OuterCfg()
    got = apply(cfg, read(cfg, {"first.height": "0.8", "first.colour": "blue", "first.on": "false",
                                "first.size": "0.5,4.5", "first.count": "7", "second.height": "none",
                                "second.label": "b", "rate": "10"}), startup=True)
    assert got.first.height == 0.8 and got.first.colour is Colour.BLUE and got.first.on is False
    assert got.first.size == (0.5, 4.5) and got.first.count == 7 and isinstance(got.first.count, int)
    assert got.second.height is None and got.second.label == "b" and got.rate == 10.0
    assert cfg == OuterCfg()  # untouched


def test_a_directly_built_cfg_is_validated_and_stored_as_its_types():
    inner = InnerCfg(gain=2, colour="blue", size=[1, 2])  # type: ignore[arg-type]
    assert isinstance(inner.gain, float) and inner.colour is Colour.BLUE and inner.size == (1.0, 2.0)
    with pytest.raises(CfgError, match=r"^size=\(1\.0, 5\.0\): element 1: out of range, must be < 5"):
        InnerCfg(size=(1.0, 5.0))
    with pytest.raises(CfgError, match=r"^colour='green': must be one of red, blue$"):
        InnerCfg(colour="green")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="needs a spec"):

        @dataclass(frozen=True)
        class Unchecked:
            x: float = 1.0

            def __post_init__(self) -> None:
                check(self)

        Unchecked()
    with pytest.raises(TypeError, match="default 0.0"):
        num(0.0, gt=0.0, unit="m")


def test_names_bare_dotted_ambiguous_and_aliased():
    cfg = OuterCfg()
    assert read(cfg, {"rate": 1}) == {"rate": 1.0}
    with pytest.raises(CfgError, match=r"^gain: ambiguous, use one of first\.gain, second\.gain$"):
        read(cfg, {"gain": 2})
    assert read(cfg, {"gain": 2}, aliases={"gain": "second.gain"}) == {"second.gain": 2.0}
    with pytest.raises(CfgError, match=r"^first\.nope: unknown parameter$"):
        read(cfg, {"first.nope": 2})
    with pytest.raises(CfgError, match=r"^first\.count: takes effect only at start-up"):
        apply(cfg, read(cfg, {"first.count": 2}), startup=False)
    with pytest.raises(CfgError, match=r"^second\.count=7: must be <= 5 when gain=6\.0 > 5$"):
        apply(cfg, read(cfg, {"second.gain": 6, "second.count": 7}), startup=True)
    assert params(cfg, {"g": "second.gain"}) == {
        "first.gain": 1.0, "first.count": 3.0, "second.gain": 1.0, "second.count": 3.0, "rate": 5.0, "g": 1.0}


def test_check_live_names_the_first_changed_start_up_field():
    old = OuterCfg()
    check_live(old, apply(old, {"first.gain": 3.0}, startup=False))
    with pytest.raises(CfgError, match=r"^second\.size: takes effect only at start-up"):
        check_live(old, apply(old, {"second.size": (1.0, 1.0)}, startup=True))


PATHS = [leaf.path for leaf in leaves(CarryCfg())]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10_000),
    st.floats(-1.0, 2.0).map(str),
    st.sampled_from(["abc", "", "none", "leader", "min_jerk", "1e9"]),
)


@given(st.dictionaries(st.sampled_from(PATHS), VALUES, max_size=6), st.booleans())
def test_apply_is_all_or_none(updates, startup):
    cfg = CarryCfg()
    try:
        new = apply(cfg, read(cfg, updates), startup=startup)
    except CfgError as e:  # named: the field itself, or one its section constrains it by
        named = [leaf.path for leaf in leaves(cfg) if leaf.path.endswith(e.name)]
        assert len(named) == 1
        assert any(path.rpartition(".")[0] == named[0].rpartition(".")[0] for path in updates)
    else:
        got = {leaf.path: leaf.value for leaf in leaves(new)}
        before = {leaf.path: leaf.value for leaf in leaves(cfg)}
        for path, value in got.items():
            if path in updates:
                assert value == next(leaf.spec for leaf in leaves(cfg) if leaf.path == path).parse(updates[path])
            else:
                assert value == before[path]
    assert cfg == CarryCfg()
