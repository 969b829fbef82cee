"""The control panel: widgets, their callbacks, read-outs and live plots.

:func:`build_gui` builds it one folder at a time (``_run_folder``,
``_gains_folder``, ...). Callbacks (run by viser on its thread pool) only call
the methods of an :class:`~app.actions.Actions`, which record the request for
the loop thread; the loop thread shows its results through the ``show_*`` and
``sync_*`` methods of :class:`Gui`.
Every value a browser sends passes the :class:`~app.widgets.InputGate` first,
and every callback re-checks it (:func:`~app.widgets.on_checked`); numbers are
typed into boxes and applied on Enter (:class:`~app.widgets.NumberField`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, Literal, Mapping, Optional, Sequence, Tuple

import numpy as np
import viser
from viser import uplot

from continuum import planning

from .actions import Actions
from .controls import Settings
from .scene import PRESETS, legend_html
from .widgets import InputGate, NumberField, VectorField, on_checked, set_value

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
    return NumberField(
        gui,
        label,
        value,
        lo,
        hi,
        on_change,
        unit=unit,
        scale=scale,
        log=log,
        step=0.05 if key == "dropout" else None,
        hint=hint,
    )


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
    clean_screenshots: viser.GuiCheckboxHandle
    presets: Dict[str, viser.GuiButtonHandle]
    """The camera preset buttons by label (:data:`app.scene.PRESETS`)."""
    legend: viser.GuiHtmlHandle
    keys: viser.GuiMarkdownHandle
    shortcuts: Dict[str, Any]
    """The keyboard commands by hotkey (:data:`SHORTCUTS`)."""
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
            set_value(self.planner, settings.planner)
        set_value(self.pause, bool(settings.paused))

    def sync_obstacles(self, uids: Sequence[int], selected: Optional[int]) -> None:
        options = tuple(f"obstacle {u}" for u in uids) or ("(none)",)
        self.obstacle.options = options
        want = f"obstacle {selected}" if selected is not None else options[0]
        if want in options:
            set_value(self.obstacle, want)
        has = bool(uids)
        for h in (self.velocity, self.position, self.remove_obstacle):
            h.disabled = not has
        self.motion.visible = has  # (button groups cannot be disabled)

    def selected_uid(self) -> Optional[int]:
        return _selected_uid(self.obstacle)

    def show_paused(self, paused: bool) -> None:
        set_value(self.pause, bool(paused))

    def show_planner(self, name: str) -> None:
        """Show the planner in force (after a refused change)."""
        if name in self.planner.options:
            set_value(self.planner, name)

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


def _selected_uid(obstacle: viser.GuiDropdownHandle) -> Optional[int]:
    """The uid of the obstacle selected in the Obstacles menu (None: none)."""
    v = obstacle.value
    if not v.startswith("obstacle ") or not v[9:].isdigit():
        return None
    return int(v[9:])


def _plot(gui: viser.GuiApi, title: str, series: Sequence[uplot.Series], n_y: int) -> viser.GuiUplotHandle:
    data = tuple(np.zeros(2) for _ in range(n_y + 1))
    data[0][1] = 1.0
    return gui.add_uplot(
        data,
        (uplot.Series(label="t (s)"), *series),
        title=title,
        scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
        legend=uplot.Legend(show=True),
        aspect=1.6,
    )


def _on_click(button: viser.GuiButtonHandle, action: Callable[[], object]) -> None:
    """Call ``action()`` on each click of ``button``."""

    def clicked(event) -> None:
        action()

    button.on_click(clicked)


def _setter(actions: Actions, key: str) -> Callable[[Any], None]:
    """A callback setting the parameter ``key`` to the value it is given."""

    def set_param(value) -> None:
        actions.set_param(**{key: value})

    return set_param


def _run_folder(
    gui: viser.GuiApi, actions: Actions, s: Settings, scenario_names: Sequence[str], current: str
) -> Dict[str, Any]:
    """Run: pause, single step, reset, the Scenario and Planner menus, screenshot, record."""
    with gui.add_folder("Run"):
        h: Dict[str, Any] = {"error": gui.add_markdown("", visible=False)}
        h["pause"] = gui.add_checkbox("Pause", initial_value=s.paused)
        h["step"] = gui.add_button("Single step", icon=viser.Icon.PLAYER_TRACK_NEXT)
        h["reset"] = gui.add_button("Reset (new random estimate)", icon=viser.Icon.REFRESH)
        options = tuple(scenario_names) if current in scenario_names else (current, *scenario_names)
        h["scenario"] = gui.add_dropdown("Scenario", options, initial_value=current)
        h["planner"] = gui.add_dropdown("Planner", planning.names(), initial_value=s.planner)
        h["screenshot"] = gui.add_button("Screenshot", icon=viser.Icon.CAMERA)
        h["record"] = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD, color="red")
        h["stop"] = gui.add_button("Stop recording", icon=viser.Icon.PLAYER_STOP, disabled=True)
        h["status"] = gui.add_markdown("")
    on_checked(h["pause"], _setter(actions, "paused"))
    _on_click(h["step"], actions.step_once)
    _on_click(h["reset"], actions.reset)
    on_checked(h["scenario"], actions.load_scenario, clients_only=True)  # not when the server shows the loaded one
    on_checked(h["planner"], _setter(actions, "planner"))

    @h["screenshot"].on_click
    def _(event) -> None:  # viser runs this on its thread pool, never on the loop thread
        if event.client is not None:
            actions.screenshot_for(event.client)

    _on_click(h["record"], actions.start_recording)
    _on_click(h["stop"], actions.stop_recording)
    return h


#: The Gains folder's fields and their hints.
GAIN_HINTS = {
    "Q": "filter process noise (times I)",
    "R": "filter measurement noise (times I)",
    "eta": "repulsive gain, eq. (27)",
    "rho0": "influence distance, eq. (25)",
    "c": "attractive gain, eq. (26)",
}
#: The Sensor folder's fields and their hints.
SENSOR_HINTS = {"sigma": "simulated tracker noise std", "dropout": "probability that a tick has no measurement"}


def _fields(gui: viser.GuiApi, actions: Actions, s: Settings, hints: Mapping[str, str]) -> Dict[str, NumberField]:
    """One number field per key of ``hints``, each setting its own parameter."""
    return {key: _field(gui, key, getattr(s, key), _setter(actions, key), hint) for key, hint in hints.items()}


def _gains_folder(gui: viser.GuiApi, actions: Actions, s: Settings) -> Dict[str, Any]:
    """Gains (live): Q, R, eta, rho0, c and the Table I button."""
    with gui.add_folder("Gains (live)"):
        sliders = _fields(gui, actions, s, GAIN_HINTS)
        paper_values = gui.add_button("Paper values (Table I)")
    _on_click(paper_values, actions.paper_values)
    return {"sliders": sliders, "paper_values": paper_values}


def _sensor_folder(gui: viser.GuiApi, actions: Actions, s: Settings) -> Dict[str, NumberField]:
    """Sensor: the tracker's noise and dropout."""
    with gui.add_folder("Sensor"):
        return _fields(gui, actions, s, SENSOR_HINTS)


def _obstacles_folder(gui: viser.GuiApi, actions: Actions) -> Dict[str, Any]:
    """Obstacles: the selected one's motion, velocity and position; add, remove."""
    with gui.add_folder("Obstacles"):
        obstacle = gui.add_dropdown("Selected", ("(none)",))
        motion = gui.add_button_group("Motion", ("scripted", "velocity", "hold"))

        def commit_velocity(v) -> None:  # a committed velocity sets the motion to it
            uid = _selected_uid(obstacle)
            if uid is not None:
                actions.set_obstacle_motion(uid, "velocity", v)

        def commit_position(p) -> None:
            uid = _selected_uid(obstacle)
            if uid is not None:
                actions.move_obstacle(uid, p)

        velocity = VectorField(
            gui, "Velocity", (-0.01, 0.0, 0.0), *VELOCITY_RANGE_MM_S, commit_velocity,
            unit="mm/s", scale=1000.0, hint="the selected obstacle moves at this velocity",
        )  # fmt: skip
        position = VectorField(
            gui, "Move to", (0.05, 0.0, 0.05), *POSITION_RANGE_MM, commit_position,
            unit="mm", scale=1000.0, hint="hold the selected obstacle at this point",
        )  # fmt: skip
        add_obstacle = gui.add_button("Add obstacle", icon=viser.Icon.PLUS)
        remove_obstacle = gui.add_button("Remove selected", icon=viser.Icon.TRASH)

    def set_motion(mode: str) -> None:
        uid = _selected_uid(obstacle)
        if uid is None:
            return
        if mode == "velocity":
            actions.set_obstacle_motion(uid, "velocity", velocity.value)
        else:
            actions.set_obstacle_motion(uid, {"hold": "dragged"}.get(mode, mode))

    def show_selected(_value) -> None:
        uid = _selected_uid(obstacle)
        p = actions.obstacle_position(uid) if uid is not None else None
        if p is not None:
            position.set(p)

    def remove_selected() -> None:
        uid = _selected_uid(obstacle)
        if uid is not None:
            actions.remove_obstacle(uid)

    on_checked(motion, set_motion)
    on_checked(obstacle, show_selected)
    _on_click(add_obstacle, actions.add_obstacle)
    _on_click(remove_obstacle, remove_selected)
    return {
        "obstacle": obstacle,
        "motion": motion,
        "velocity": velocity,
        "position": position,
        "add_obstacle": add_obstacle,
        "remove_obstacle": remove_obstacle,
    }


#: The View folder's checkboxes: setting -> label.
VIEW_CHECKBOXES = {
    "show_tendons": "Tendons",
    "show_arrows": "Velocity arrows",
    "show_shells": "rho0 shells",
    "clean_screenshots": "Screenshots without gizmos",
}
#: The keyboard shortcuts: viser hotkey -> (what it does, how the panel names the key).
SHORTCUTS: Dict[Literal["space", "arrowright", "R", "S"], Tuple[str, str]] = {
    "space": ("pause / run", "Space"),
    "arrowright": ("single step", "→"),
    "R": ("reset", "R"),
    "S": ("screenshot", "S"),
}


def shortcuts_markdown() -> str:
    """The list of keyboard shortcuts the View folder shows."""
    return "**Keys** (scene focused): " + " · ".join(f"`{key}` {what}" for what, key in SHORTCUTS.values())


def _view_folder(gui: viser.GuiApi, actions: Actions, s: Settings) -> Dict[str, Any]:
    """View (closed at first): what the scene draws, the camera presets, the
    legend and the keyboard shortcuts."""
    with gui.add_folder("View", expand_by_default=False):
        boxes = {key: gui.add_checkbox(label, initial_value=getattr(s, key)) for key, label in VIEW_CHECKBOXES.items()}
        presets = {label: gui.add_button(label, icon=viser.Icon.CAMERA) for label in PRESETS}
        legend = gui.add_html(legend_html())
        keys = gui.add_markdown(shortcuts_markdown())
    for key, handle in boxes.items():
        on_checked(handle, _setter(actions, key))
    for label, button in presets.items():

        def chosen(event, key=PRESETS[label]) -> None:
            if event.client is not None:
                actions.camera_preset(event.client, key)

        button.on_click(chosen)
    return {**boxes, "presets": presets, "legend": legend, "keys": keys}


def _shortcuts(gui: viser.GuiApi, actions: Actions) -> Dict[Any, Any]:
    """The keyboard shortcuts of :data:`SHORTCUTS`, as viser commands with hotkeys
    (also in viser's command palette, Ctrl/Cmd+K)."""
    handles = {key: gui.add_command(what.capitalize(), hotkey=key) for key, (what, _) in SHORTCUTS.items()}

    def screenshot(event) -> None:
        if event.client is not None:
            actions.screenshot_for(event.client)

    callbacks = {
        "space": lambda event: actions.toggle_pause(),
        "arrowright": lambda event: actions.step_once(),
        "R": lambda event: actions.reset(),
        "S": screenshot,
    }
    for key, handle in handles.items():
        handle.on_trigger(callbacks[key])
    return handles


def _plots_folder(gui: viser.GuiApi) -> Dict[str, Any]:
    """Plots (last 20 s): tip error, clearance, tendon lengths."""
    colours = ("#d62728", "#2ca02c", "#1f77b4")
    true = tuple(uplot.Series(label=f"l{i + 1}", stroke=colours[i], width=1.5) for i in range(3))
    est = tuple(uplot.Series(label=f"l{i + 1} est", stroke=colours[i], width=1.0, dash=(4.0, 3.0)) for i in range(3))
    with gui.add_folder("Plots (last 20 s)"):
        error = (uplot.Series(label="error", stroke="#d62728", width=1.5),)
        clearance = (uplot.Series(label="clearance", stroke="#1f77b4", width=1.5),)
        return {
            "plot_error": _plot(gui, "tip estimation error (mm)", error, 1),
            "plot_clearance": _plot(gui, "clearance (mm)", clearance, 1),
            "plot_tendons": _plot(gui, "tendon lengths (mm): true, estimated dashed", true + est, 6),
        }


def build_gui(
    server: viser.ViserServer, actions: Actions, settings: Settings, scenario_names: Sequence[str], current: str
) -> Gui:
    """Create the control panel, one folder after the other, showing
    ``settings``; every callback calls one of ``actions``."""
    gui = server.gui
    gui.configure_theme(control_width="medium", show_share_button=False)
    run = _run_folder(gui, actions, settings, scenario_names, current)
    gains = _gains_folder(gui, actions, settings)
    sensor = _sensor_folder(gui, actions, settings)
    obstacles = _obstacles_folder(gui, actions)
    view = _view_folder(gui, actions, settings)
    shortcuts = _shortcuts(gui, actions)
    with gui.add_folder("Read-outs"):
        readouts = gui.add_markdown("waiting for the first tick")
    plots = _plots_folder(gui)
    return Gui(
        server=server,
        sliders={**gains["sliders"], **sensor},
        paper_values=gains["paper_values"],
        dropout=sensor["dropout"],
        readouts=readouts,
        gate=InputGate.install(server),
        shortcuts=shortcuts,
        **run,
        **obstacles,
        **view,
        **plots,
    )
