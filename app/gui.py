"""The control panel: widgets, their callbacks, read-outs and live plots.

Callbacks (run by viser on its thread pool) only call the :class:`~app.application.App`
action methods, which write the shared snapshot; the loop thread refreshes
the read-outs and plots through :meth:`Gui.show_readouts` / :meth:`Gui.show_plots`.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Dict, Optional, Sequence

import numpy as np
import viser
from viser import uplot

if TYPE_CHECKING:  # pragma: no cover
    from .application import App

__all__ = ["LogSlider", "Gui", "build_gui", "SLIDER_RANGES"]

#: Log10 ranges of the log-scaled sliders (name: (label, unit, lo, hi)).
SLIDER_RANGES = {
    "Q": ("Q", "m²", -14.0, -6.0),
    "R": ("R", "m²", -10.0, -4.0),
    "eta": ("eta", "", -11.0, -5.0),
    "rho0": ("rho0", "m", -3.0, -0.7),
    "c": ("c", "1/s", -1.0, 1.3),
    "sigma": ("sigma", "m", -6.0, -2.0),
}
_STEP = 0.01


def _fmt(value: float) -> str:
    return f"{value:.1e}"


class LogSlider:
    """A slider over log10(value) whose label shows the value in scientific
    notation. The exact value is kept: a slider position within half a step
    of log10(value) leaves the value as it is (so Table I's 2.5e-7 stays
    2.5e-7 and does not become 10**-6.60)."""

    def __init__(self, gui: viser.GuiApi, key: str, value: float, on_change: Callable[[float], None], hint: str = ""):
        label, unit, lo, hi = SLIDER_RANGES[key]
        self.name, self.unit, self.lo, self.hi = label, unit, lo, hi
        self._lock = threading.Lock()
        self.value = float(value)
        marks = tuple((float(e), f"1e{e}") for e in range(math.ceil(lo), math.floor(hi) + 1)
                      if (e - math.ceil(lo)) % (2 if hi - lo > 5 else 1) == 0)
        self.handle = gui.add_slider(self._label(), min=lo, max=hi, step=_STEP, initial_value=self._position(value),
                                     marks=marks, hint=hint or f"log10 of {label}")
        self._on_change = on_change

        @self.handle.on_update
        def _(event) -> None:
            x = float(self.handle.value)
            with self._lock:
                if self.value > 0 and abs(x - math.log10(self.value)) <= _STEP / 2 + 1e-9:
                    return
                self.value = 10.0 ** x
                value = self.value
            self.handle.label = self._label()
            self._on_change(value)

    def _label(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.name} {_fmt(self.value)}{unit}"

    def _position(self, value: float) -> float:
        x = math.log10(value) if value > 0 else self.lo
        return float(min(max(round(round(x / _STEP) * _STEP, 6), self.lo), self.hi))

    def set(self, value: float) -> None:
        """Show an exact value (from the server); does not call on_change."""
        with self._lock:
            self.value = float(value)
        self.handle.label = self._label()
        self.handle.value = self._position(value)


@dataclass
class Gui:
    """Handles of the control panel (viser-example style)."""

    server: viser.ViserServer
    pause: viser.GuiCheckboxHandle
    step: viser.GuiButtonHandle
    reset: viser.GuiButtonHandle
    scenario: viser.GuiDropdownHandle
    planner: viser.GuiDropdownHandle
    sliders: Dict[str, LogSlider]
    paper_values: viser.GuiButtonHandle
    dropout: viser.GuiSliderHandle
    obstacle: viser.GuiDropdownHandle
    motion: viser.GuiButtonGroupHandle
    velocity: viser.GuiVector3Handle
    position: viser.GuiVector3Handle
    add_obstacle: viser.GuiButtonHandle
    remove_obstacle: viser.GuiButtonHandle
    show_tendons: viser.GuiCheckboxHandle
    show_arrows: viser.GuiCheckboxHandle
    show_shells: viser.GuiCheckboxHandle
    screenshot: viser.GuiButtonHandle
    record: viser.GuiButtonHandle
    stop: viser.GuiButtonHandle
    status: viser.GuiMarkdownHandle
    error: viser.GuiMarkdownHandle
    readouts: viser.GuiMarkdownHandle
    plot_error: viser.GuiUplotHandle
    plot_clearance: viser.GuiUplotHandle
    plot_tendons: viser.GuiUplotHandle

    # ---- called by the loop thread -------------------------------------------------
    def sync_settings(self, settings) -> None:
        """Show the values of a (new) scenario's settings."""
        for key in ("Q", "R", "eta", "rho0", "c", "sigma"):
            self.sliders[key].set(getattr(settings, key))
        self.planner.value = settings.planner
        self.dropout.value = float(settings.dropout)
        self.pause.value = bool(settings.paused)

    def sync_obstacles(self, uids: Sequence[int], selected: Optional[int]) -> None:
        options = tuple(f"obstacle {u}" for u in uids) or ("(none)",)
        self.obstacle.options = options
        want = f"obstacle {selected}" if selected is not None else options[0]
        if want in options:
            self.obstacle.value = want
        has = bool(uids)
        for h in (self.velocity, self.position, self.remove_obstacle):
            h.disabled = not has
        self.motion.visible = has  # (button groups cannot be disabled)

    def selected_uid(self) -> Optional[int]:
        v = self.obstacle.value
        if not v.startswith("obstacle "):
            return None
        return int(v.split()[1])

    def show_error(self, text: Optional[str]) -> None:
        self.error.content = text or ""
        self.error.visible = bool(text)

    def show_status(self, text: str) -> None:
        self.status.content = text

    def show_readouts(self, text: str) -> None:
        self.readouts.content = text

    def show_recording(self, recording: bool) -> None:
        self.record.disabled = recording
        self.stop.disabled = not recording

    def show_plots(self, t, tip_err_mm, clearance_mm, q_true_mm, q_est_mm) -> None:
        self.plot_error.data = (t, tip_err_mm)
        self.plot_clearance.data = (t, clearance_mm)
        self.plot_tendons.data = (t, *q_true_mm, *q_est_mm)


def _plot(gui: viser.GuiApi, title: str, series: Sequence[uplot.Series], n_y: int) -> viser.GuiUplotHandle:
    data = tuple(np.zeros(2) for _ in range(n_y + 1))
    data[0][1] = 1.0
    return gui.add_uplot(
        data, (uplot.Series(label="t (s)"), *series), title=title,
        scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
        legend=uplot.Legend(show=True), aspect=1.6)


def build_gui(server: viser.ViserServer, app: "App", scenario_names: Sequence[str], current: str) -> Gui:
    """Create the control panel; every callback calls an ``app`` action."""
    gui = server.gui
    gui.configure_theme(control_width="medium", show_share_button=False)
    s = app.controls.settings
    colours = ("#d62728", "#2ca02c", "#1f77b4")

    with gui.add_folder("Run"):
        error = gui.add_markdown("", visible=False)
        pause = gui.add_checkbox("Pause", initial_value=s.paused)
        step = gui.add_button("Single step", icon=viser.Icon.PLAYER_TRACK_NEXT)
        reset = gui.add_button("Reset (new random estimate)", icon=viser.Icon.REFRESH)
        options = tuple(scenario_names) if current in scenario_names else (current, *scenario_names)
        scenario = gui.add_dropdown("Scenario", options, initial_value=current)
        planner = gui.add_dropdown("Planner", ("safe", "paper", "none"), initial_value=s.planner)
        screenshot = gui.add_button("Screenshot", icon=viser.Icon.CAMERA)
        record = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD, color="red")
        stop = gui.add_button("Stop recording", icon=viser.Icon.PLAYER_STOP, disabled=True)
        status = gui.add_markdown("")

    with gui.add_folder("Gains (live)"):
        sliders = {
            "Q": LogSlider(gui, "Q", s.Q, lambda v: app.set_param(Q=v), "filter process noise (times I), log10"),
            "R": LogSlider(gui, "R", s.R, lambda v: app.set_param(R=v), "filter measurement noise (times I), log10"),
            "eta": LogSlider(gui, "eta", s.eta, lambda v: app.set_param(eta=v), "repulsive gain, eq. (27), log10"),
            "rho0": LogSlider(gui, "rho0", s.rho0, lambda v: app.set_param(rho0=v), "influence distance, eq. (25), log10"),
            "c": LogSlider(gui, "c", s.c, lambda v: app.set_param(c=v), "attractive gain, eq. (26), log10"),
        }
        paper_values = gui.add_button("Paper values (Table I)")

    with gui.add_folder("Sensor"):
        sliders["sigma"] = LogSlider(gui, "sigma", s.sigma, lambda v: app.set_param(sigma=v),
                                     "simulated tracker noise std, log10")
        dropout = gui.add_slider("dropout", min=0.0, max=0.95, step=0.05, initial_value=float(s.dropout),
                                 hint="probability that a tick has no measurement")

    with gui.add_folder("Obstacles"):
        obstacle = gui.add_dropdown("Selected", ("(none)",))
        motion = gui.add_button_group("Motion", ("scripted", "velocity", "hold"))
        velocity = gui.add_vector3("Velocity (mm/s)", (-10.0, 0.0, 0.0), step=1.0)
        position = gui.add_vector3("Move to (mm)", (50.0, 0.0, 50.0), step=1.0,
                                   hint="hold the selected obstacle at this point")
        add_obstacle = gui.add_button("Add obstacle", icon=viser.Icon.PLUS)
        remove_obstacle = gui.add_button("Remove selected", icon=viser.Icon.TRASH)

    with gui.add_folder("View", expand_by_default=False):
        show_tendons = gui.add_checkbox("Tendons", initial_value=s.show_tendons)
        show_arrows = gui.add_checkbox("Velocity arrows", initial_value=s.show_arrows)
        show_shells = gui.add_checkbox("rho0 shells", initial_value=s.show_shells)

    with gui.add_folder("Read-outs"):
        readouts = gui.add_markdown("waiting for the first tick")

    with gui.add_folder("Plots (last 20 s)"):
        plot_error = _plot(gui, "tip estimation error (mm)", (uplot.Series(label="error", stroke="#d62728", width=1.5),), 1)
        plot_clearance = _plot(gui, "clearance (mm)", (uplot.Series(label="clearance", stroke="#1f77b4", width=1.5),), 1)
        plot_tendons = _plot(
            gui, "tendon lengths (mm): true, estimated dashed",
            tuple(uplot.Series(label=f"l{i + 1}", stroke=colours[i], width=1.5) for i in range(3))
            + tuple(uplot.Series(label=f"l{i + 1} est", stroke=colours[i], width=1.0, dash=(4.0, 3.0)) for i in range(3)),
            6)

    g = Gui(server=server, pause=pause, step=step, reset=reset, scenario=scenario, planner=planner, sliders=sliders,
            paper_values=paper_values, dropout=dropout, obstacle=obstacle, motion=motion, velocity=velocity,
            position=position, add_obstacle=add_obstacle, remove_obstacle=remove_obstacle,
            show_tendons=show_tendons, show_arrows=show_arrows, show_shells=show_shells, screenshot=screenshot,
            record=record, stop=stop, status=status, error=error, readouts=readouts, plot_error=plot_error,
            plot_clearance=plot_clearance, plot_tendons=plot_tendons)

    # ---- callbacks: each only calls an App action ------------------------------------
    @pause.on_update
    def _(event) -> None:
        app.set_param(paused=bool(pause.value))

    @step.on_click
    def _(event) -> None:
        app.step_once()

    @reset.on_click
    def _(event) -> None:
        app.reset()

    @scenario.on_update
    def _(event) -> None:
        if event.client is not None:  # not when the server shows the loaded one
            app.load_scenario(scenario.value)

    @planner.on_update
    def _(event) -> None:
        app.set_param(planner=planner.value)

    @paper_values.on_click
    def _(event) -> None:
        app.paper_values()

    @dropout.on_update
    def _(event) -> None:
        app.set_param(dropout=float(dropout.value))

    @motion.on_click
    def _(event) -> None:
        uid = g.selected_uid()
        if uid is not None:
            mode = {"hold": "dragged"}.get(motion.value, motion.value)
            app.set_obstacle_motion(uid, mode, tuple(v / 1000.0 for v in velocity.value))

    @obstacle.on_update
    def _(event) -> None:
        uid = g.selected_uid()
        p = app.obstacle_position(uid) if uid is not None else None
        if p is not None:
            position.value = tuple(round(1000.0 * float(x), 1) for x in p)

    @position.on_update
    def _(event) -> None:
        uid = g.selected_uid()
        if event.client is not None and uid is not None:
            app.move_obstacle(uid, tuple(v / 1000.0 for v in position.value))

    @add_obstacle.on_click
    def _(event) -> None:
        app.add_obstacle()

    @remove_obstacle.on_click
    def _(event) -> None:
        uid = g.selected_uid()
        if uid is not None:
            app.remove_obstacle(uid)

    for key, handle in (("show_tendons", show_tendons), ("show_arrows", show_arrows), ("show_shells", show_shells)):
        def cb(event, key=key, handle=handle) -> None:
            app.set_param(**{key: bool(handle.value)})
        handle.on_update(cb)

    @screenshot.on_click
    def _(event) -> None:
        # viser runs this on its thread pool, never on the loop thread
        if event.client is not None:
            app.screenshot_for(event.client)

    @record.on_click
    def _(event) -> None:
        app.start_recording()

    @stop.on_click
    def _(event) -> None:
        app.stop_recording()

    return g
