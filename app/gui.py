"""The control panel: widgets, their callbacks, read-outs and live plots.

Callbacks (run by viser on its thread pool) only call the :class:`~app.application.App`
action methods, which write the shared snapshot; the loop thread refreshes
the read-outs and plots through :meth:`Gui.show_readouts` / :meth:`Gui.show_plots`.
Every value a browser sends passes the :class:`~app.widgets.InputGate` first,
and every callback re-checks it (:func:`~app.widgets.on_checked`); numbers are
typed into boxes and applied on Enter (:class:`~app.widgets.NumberField`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Dict, Optional, Sequence

import numpy as np
import viser
from viser import uplot

from .widgets import InputGate, NumberField, VectorField, on_checked

if TYPE_CHECKING:  # pragma: no cover
    from .application import App

__all__ = ["Gui", "build_gui", "NUMBER_FIELDS", "POSITION_RANGE_MM", "VELOCITY_RANGE_MM_S"]

#: The number fields: key -> (label, display unit, display units per stored
#: unit, lo, hi (stored units), log scale).
NUMBER_FIELDS = {
    "Q": ("Q", "m²", 1.0, 1e-14, 1e-6, True),
    "R": ("R", "m²", 1.0, 1e-10, 1e-4, True),
    "eta": ("eta", "", 1.0, 1e-11, 1e-5, True),
    "rho0": ("rho0", "mm", 1000.0, 1e-3, 0.2, True),
    "c": ("c", "1/s", 1.0, 0.1, 20.0, True),
    "sigma": ("sigma", "mm", 1000.0, 1e-6, 1e-2, True),
    "dropout": ("dropout", "", 1.0, 0.0, 0.95, False),
}
#: Move-to: each coordinate within this (mm).
POSITION_RANGE_MM = (-300.0, 300.0)
#: Velocity: each component within this (mm/s).
VELOCITY_RANGE_MM_S = (-100.0, 100.0)


def _field(gui: viser.GuiApi, key: str, value: float, on_change, hint: str) -> NumberField:
    label, unit, scale, lo, hi, log = NUMBER_FIELDS[key]
    return NumberField(gui, label, value, lo, hi, on_change, unit=unit, scale=scale, log=log,
                       step=0.05 if key == "dropout" else None, hint=hint)


@dataclass
class Gui:
    """Handles of the control panel (viser-example style)."""

    server: viser.ViserServer
    pause: viser.GuiCheckboxHandle
    step: viser.GuiButtonHandle
    reset: viser.GuiButtonHandle
    scenario: viser.GuiDropdownHandle
    planner: viser.GuiDropdownHandle
    sliders: Dict[str, NumberField]
    """The number fields by setting name (Q, R, eta, rho0, c, sigma, dropout)."""
    paper_values: viser.GuiButtonHandle
    dropout: NumberField
    obstacle: viser.GuiDropdownHandle
    motion: viser.GuiButtonGroupHandle
    velocity: VectorField
    position: VectorField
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
    gate: InputGate

    # ---- called by the loop thread -------------------------------------------------
    def sync_settings(self, settings) -> None:
        """Show the values of a (new) scenario's settings."""
        for key in NUMBER_FIELDS:
            self.sliders[key].set(getattr(settings, key))
        if settings.planner in self.planner.options:
            self.planner.value = settings.planner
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
        if not v.startswith("obstacle ") or not v[9:].isdigit():
            return None
        return int(v[9:])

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
            "Q": _field(gui, "Q", s.Q, lambda v: app.set_param(Q=v), "filter process noise (times I)"),
            "R": _field(gui, "R", s.R, lambda v: app.set_param(R=v), "filter measurement noise (times I)"),
            "eta": _field(gui, "eta", s.eta, lambda v: app.set_param(eta=v), "repulsive gain, eq. (27)"),
            "rho0": _field(gui, "rho0", s.rho0, lambda v: app.set_param(rho0=v), "influence distance, eq. (25)"),
            "c": _field(gui, "c", s.c, lambda v: app.set_param(c=v), "attractive gain, eq. (26)"),
        }
        paper_values = gui.add_button("Paper values (Table I)")

    with gui.add_folder("Sensor"):
        sliders["sigma"] = _field(gui, "sigma", s.sigma, lambda v: app.set_param(sigma=v),
                                  "simulated tracker noise std")
        sliders["dropout"] = dropout = _field(gui, "dropout", s.dropout, lambda v: app.set_param(dropout=v),
                                              "probability that a tick has no measurement")

    with gui.add_folder("Obstacles"):
        obstacle = gui.add_dropdown("Selected", ("(none)",))
        motion = gui.add_button_group("Motion", ("scripted", "velocity", "hold"))

        def commit_velocity(v) -> None:  # a committed velocity sets the motion to it
            uid = g.selected_uid()
            if uid is not None:
                app.set_obstacle_motion(uid, "velocity", v)

        def commit_position(p) -> None:
            uid = g.selected_uid()
            if uid is not None:
                app.move_obstacle(uid, p)

        velocity = VectorField(gui, "Velocity", (-0.01, 0.0, 0.0), *VELOCITY_RANGE_MM_S, commit_velocity,
                               unit="mm/s", scale=1000.0, hint="the selected obstacle moves at this velocity")
        position = VectorField(gui, "Move to", (0.05, 0.0, 0.05), *POSITION_RANGE_MM, commit_position,
                               unit="mm", scale=1000.0, hint="hold the selected obstacle at this point")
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
            plot_clearance=plot_clearance, plot_tendons=plot_tendons, gate=InputGate.install(server))

    # ---- callbacks: each only calls an App action, with a checked value ----------
    on_checked(pause, lambda v: app.set_param(paused=v))

    @step.on_click
    def _(event) -> None:
        app.step_once()

    @reset.on_click
    def _(event) -> None:
        app.reset()

    on_checked(scenario, app.load_scenario, clients_only=True)  # not when the server shows the loaded one
    on_checked(planner, lambda v: app.set_param(planner=v))

    @paper_values.on_click
    def _(event) -> None:
        app.paper_values()

    def set_motion(mode: str) -> None:
        uid = g.selected_uid()
        if uid is None:
            return
        if mode == "velocity":
            app.set_obstacle_motion(uid, "velocity", velocity.value)
        else:
            app.set_obstacle_motion(uid, {"hold": "dragged"}.get(mode, mode))

    on_checked(motion, set_motion)

    def show_selected(_value) -> None:
        uid = g.selected_uid()
        p = app.obstacle_position(uid) if uid is not None else None
        if p is not None:
            position.set(p)

    on_checked(obstacle, show_selected)

    @add_obstacle.on_click
    def _(event) -> None:
        app.add_obstacle()

    @remove_obstacle.on_click
    def _(event) -> None:
        uid = g.selected_uid()
        if uid is not None:
            app.remove_obstacle(uid)

    for key, handle in (("show_tendons", show_tendons), ("show_arrows", show_arrows), ("show_shells", show_shells)):
        on_checked(handle, lambda v, key=key: app.set_param(**{key: v}))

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
