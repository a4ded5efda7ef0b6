"""The GUI panel: FSM and mode, controller parameters, simulator reset/pause, leader grip, service
health, last errors, the live plots. A thin viser shell: its callbacks only turn a person's input
into a `web_ui.requests.PanelInput` and submit it (the app puts it on an inbox); the view loop owns
the widgets and pushes new values into them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from protocol.messages import FSM_STATES, MODES, ControllerTelemetry
from protocol.vocabulary import Mode, StopCause
from web_ui.history import FIGURES, Figure
from web_ui.plots import AXES, TICK_INCREMENTS, unit_of
from web_ui.requests import Estop, PanelInput, Reset, SetGrip, SetMode, SetParam, ShowAxis, TogglePause

SERIES_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
FSM_COLORS = {"0": "#7f7f7f", "TV": "#ff7f0e", "V": "#17becf", "T0": "#bcbd22"}
PAPER_PARAMS = ("k", "b", "m", "T", "V_default")  # the paper's symbols, shown first


def estop_markdown(engaged: bool, causes: tuple[StopCause, ...]) -> str:
    """The safety stop in words: what stopped the robot, or that it follows."""
    if not engaged:
        return "following (**E-STOP** stops it)"
    return f"**STOPPED**: {', '.join(STOP_CAUSE_TEXT.get(c, str(c)) for c in causes) or 'engaged'}"


def fsm_text(tel: ControllerTelemetry) -> str:
    """The FSM line: the 1-DoF state, or each planar FSM's state with what it runs on."""
    if tel.planar and tel.plane_fsm:
        names = tel.plane_fsm_axes + ("?",) * (len(tel.plane_fsm) - len(tel.plane_fsm_axes))
        states = " ".join(f"{n} {s}" for n, s in zip(names, tel.plane_fsm, strict=False))
    else:
        states = tel.fsm
    return f"{states} · {tel.mode}" + (" · STOPPED" if tel.estop else "")


def plot_title(fig: Figure, axis: str) -> str:
    return f"{fig.title}, {axis} [{unit_of(fig.key, axis)}]"


class ModeShown:
    """Which mode the panel's selector shows: a person's choice, until the controller's telemetry has
    had `grace` seconds to confirm it; after that, whatever the telemetry says (a refused choice, or a
    mode changed elsewhere: another tab, the `cocarry` CLI).

    It compares telemetry with the mode it last showed, never with the selector's own value: viser's
    thread sets that value before the person's callback runs, so read in between, a fresh choice
    looked like a stale one, was reverted, and the callback then sent the reverted mode.
    """

    def __init__(self, initial: str = MODES[0], grace: float = 2.0) -> None:
        self.mode = initial
        self.grace = grace  # [s]
        self._chosen_at = -math.inf  # [s] monotonic

    def chosen(self, mode: str, now: float) -> None:
        """A person picked `mode` (its request is on its way to the controller)."""
        self.mode, self._chosen_at = mode, now

    def shown(self, mode: str) -> None:
        """The program put `mode` into the selector (a query's answer)."""
        self.mode = mode

    def follow(self, telemetry_mode: str, now: float) -> str | None:
        """The mode to put into the selector now, or None to leave it."""
        if telemetry_mode == self.mode or now - self._chosen_at <= self.grace:
            return None
        self.mode = telemetry_mode
        return telemetry_mode


STOP_CAUSE_TEXT = {
    StopCause.OPERATOR: "e-stop pressed",
    StopCause.FALLEN: "the robot has fallen",
    StopCause.FORCE: "force over its limit",
    StopCause.BEAM_SPEED: "beam speed over its limit",
}


def set_value(handle: Any, value: object) -> None:
    """`handle.value = value` for a viser input: viser 1.1.1 declares the setter apart from the
    getter, so type checkers read `value` as read-only."""
    handle.value = value


def paper_symbol(name: str) -> str | None:
    """The paper's symbol a parameter name stands for (`k`, `k_xy`, `follower.T`, `m_default`), or None."""
    tail = name.rsplit(".", 1)[-1]
    for candidate in (name, tail, tail.split("_", 1)[0]):
        if candidate in PAPER_PARAMS:
            return candidate
    return None


def param_order(name: str) -> tuple[int, str]:
    """Sort key: the paper's k, b, m, T, V_default first (in that order), then the rest alphabetically."""
    sym = paper_symbol(name)
    return (PAPER_PARAMS.index(sym) if sym is not None else len(PAPER_PARAMS), name.lower())


def param_step(value: float) -> float:
    """A step for a number input: about a hundredth of the value's magnitude, a power of ten."""
    mag = abs(float(value))
    return 10.0 ** math.floor(math.log10(mag / 100.0)) if mag > 0 else 0.01


class Panel:
    """Owns the GUI handles."""

    def __init__(self, server: viser.ViserServer, rig: str, submit: Callable[[PanelInput], None]) -> None:
        self.server = server
        self._submit = submit
        gui = server.gui
        # a docked panel: the canvas (and the gizmo) never lie under it
        gui.configure_theme(control_layout="fixed", control_width="medium", show_share_button=False,
                            show_logo=False, brand_color=(200, 90, 40))
        gui.add_markdown(f"**cocarry** · rig `{rig}`  \nDrag the orange-tipped handle at the beam's far end "
                         "to lead; the robot follows.")
        with gui.add_folder("Leader"):
            self.grip = gui.add_checkbox("grip", True, hint="Hold the beam (unchecked: the leader lets go)")
            self.holder = gui.add_text("handle", "free: drag the handle to lead", disabled=True)
        with gui.add_folder("Controller"):
            self.fsm = gui.add_text("FSM", "—", disabled=True, hint="Finite-state machine state (Sec. IV) · mode")
            self.mode = gui.add_dropdown("mode", MODES, initial_value=MODES[0])
        with gui.add_folder("Safety stop"):
            self.estop = gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP,
                                        hint="controller/estop: the robot finishes its step and stands; "
                                             "its hands become dampers (latching)")
            self.release = gui.add_button("Release", disabled=True, hint="follow again from where the robot stands")
            self.estop_status = gui.add_markdown("_waiting for controller/telemetry_")
        with gui.add_folder("Simulator"):
            self.reset = gui.add_button("Reset", hint="sim/reset: back to the initial scene")
            self.pause = gui.add_button("Pause", hint="sim/pause")
            self.sim_status = gui.add_markdown("")
        with gui.add_folder("Health"):
            self.health = gui.add_markdown("_starting_")
        with gui.add_folder("Errors"):
            self.errors = gui.add_markdown("_no errors_")
        with gui.add_folder("Top view"):
            self.top_view = gui.add_html("<i>waiting for sim/state</i>")
        # a set of charts per axis, only the chosen one shown: a chart's options (title, axes)
        # are never changed once made, since viser's uPlot stopped drawing new data after an
        # options change that followed a resize of the panel
        self.plots: dict[tuple[str, str], viser.GuiUplotHandle] = {}
        self.axis = AXES[0]
        with gui.add_folder("Plots (last 20 s)"):
            self.axis_select = gui.add_dropdown("axis", AXES, initial_value=AXES[0],
                                                hint="which planar degree of freedom of the beam the plots show")
            for axis in AXES:
                for fig in FIGURES:
                    self.plots[axis, fig.key] = self._add_plot(gui, fig, axis)
        self.params_folder = gui.add_folder("Controller parameters")
        with self.params_folder:
            self.config_status = gui.add_markdown("_waiting for controller/config_")
        self.params: dict[str, viser.GuiNumberHandle] = {}
        self.more_folder: viser.GuiFolderHandle | None = None
        self.param_values: dict[str, float] = {}
        self.paused = False

        @self.axis_select.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is not None:
                self._submit(ShowAxis(str(self.axis_select.value)))

        @self.mode.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is not None:  # not a value the program set
                self._submit(SetMode(Mode(str(self.mode.value))))

        @self.grip.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is not None:
                self._submit(SetGrip(event.client_id, bool(self.grip.value)))

        @self.estop.on_click
        def _(event: viser.GuiEvent) -> None:
            self._submit(Estop(True))

        @self.release.on_click
        def _(event: viser.GuiEvent) -> None:
            self._submit(Estop(False))

        @self.reset.on_click
        def _(event: viser.GuiEvent) -> None:
            self._submit(Reset())

        @self.pause.on_click
        def _(event: viser.GuiEvent) -> None:
            self._submit(TogglePause())

    def _add_plot(self, gui, fig: Figure, axis: str) -> viser.GuiUplotHandle:
        series = [uplot.Series(label="t [s]")]
        for (_, label), color in zip(fig.on(axis), SERIES_COLORS, strict=False):
            series.append(uplot.Series(label=label, stroke=color, width=1.5, scale="y"))
        for state in FSM_STATES:
            series.append(uplot.Series(label=f"→{state}", stroke=FSM_COLORS[state], width=1, dash=(4.0, 3.0),
                                       scale="fsm"))
        empty = tuple(np.zeros(0) for _ in series)
        return gui.add_uplot(
            data=empty,
            series=tuple(series),
            title=plot_title(fig, axis),
            scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True),
                    "fsm": uplot.Scale(auto=False, range=(-1.0, 1.0))},
            axes=(uplot.Axis(), uplot.Axis(scale="y", incrs=TICK_INCREMENTS, size=58)),  # room for "-0.001"
            legend=uplot.Legend(show=True, live=False),
            aspect=2.0,
            visible=axis == self.axis,
        )

    def show_axis(self, axis: str) -> None:
        """Show `axis`'s charts from now on (the view loop fills them from the history at once)."""
        if axis not in AXES:
            raise ValueError(f"axis {axis!r}: not one of {', '.join(AXES)}")
        self.axis = axis
        set_value(self.axis_select, axis)
        for (a, _), plot in self.plots.items():
            plot.visible = a == axis

    def set_plot(self, fig: Figure, data: tuple[np.ndarray, ...]) -> None:
        """New data for `fig`'s chart on the axis shown."""
        self.plots[self.axis, fig.key].data = data

    def set_params(self, params: dict[str, float]) -> None:
        """Show the controller's parameters (created on first sight, rebuilt when the set changes):
        the paper's symbols in the controller folder, the others in a collapsed one below them."""
        if set(params) != set(self.params):
            for h in self.params.values():
                h.remove()
            self.params.clear()
            if self.more_folder is not None:
                self.more_folder.remove()
            with self.params_folder:
                self.more_folder = self.server.gui.add_folder("more parameters", expand_by_default=False,
                                                              order=1e6)
            for name in sorted(params, key=param_order):
                v = float(params[name])
                folder = self.params_folder if paper_symbol(name) is not None else self.more_folder
                with folder:
                    h = self.server.gui.add_number(name, v, step=param_step(v))
                self._on_param_edit(name, h)
                self.params[name] = h
        for name, v in params.items():
            set_value(self.params[name], float(v))
        self.param_values = dict(params)

    def _on_param_edit(self, name: str, handle: viser.GuiNumberHandle) -> None:
        @handle.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client_id is not None:
                self._submit(SetParam(name, float(handle.value)))

    def revert_param(self, name: str) -> None:
        if name in self.params and name in self.param_values:
            set_value(self.params[name], self.param_values[name])

    def set_estop(self, engaged: bool, causes: tuple[StopCause, ...]) -> None:
        """Show the safety stop; Release is offered only while it is engaged."""
        text = estop_markdown(engaged, causes)
        if text != self.estop_status.content:  # the panel refreshes at 5 Hz: send changes only
            self.estop_status.content = text
            self.release.disabled = not engaged

    def set_paused(self, paused: bool) -> None:
        self.paused = paused
        self.pause.label = "Resume" if paused else "Pause"
