"""The 3-D scene: what is drawn and how one tick updates it.

Names follow viser's examples: ``/robot/truth``, ``/robot/estimate``,
``/robot/estimate/psp``, ``/sensor/tip``, ``/target`` (a gizmo) with
``/target/dot``, ``/obstacles/<uid>`` (a gizmo) with ``/sphere`` and
``/shell`` under it. Geometry comes from :mod:`continuum.viz`; the update
only assigns properties, and viser sends only the ones whose value changed.
All methods except the gizmo callbacks run on the loop thread; the gizmo
callbacks only call an :class:`~app.actions.Actions`.
"""

from __future__ import annotations

from collections import deque
from typing import Any, Dict, Optional, Sequence, Tuple, cast

import numpy as np
import viser

from continuum import kinematics, viz

from .actions import Actions
from .palette import TENDON_COLOURS

__all__ = ["SceneView", "INITIAL_CAMERA", "LEGEND"]

# colours (RGB 0-255)
TRUTH = (52, 120, 196)
GHOST = (255, 140, 26)
PSP = (235, 235, 235)
PSP_ACTIVE = (255, 221, 0)
MEAS = (216, 27, 160)
TARGET = (230, 20, 20)
OBSTACLE = (90, 90, 100)
OBSTACLE_HIT = (220, 30, 30)
SHELL = (150, 160, 190)
V_ATT = (20, 170, 60)
V_REP = (220, 40, 40)

#: What the scene's colours mean, (colour, words), for the panel's and the player's legend.
LEGEND = (
    (TRUTH, "true arm"),
    (GHOST, "estimated arm (EKF)"),
    (MEAS, "measured tip"),
    (TARGET, "target"),
    (OBSTACLE, "obstacle"),
    (OBSTACLE_HIT, "obstacle in collision"),
    (PSP_ACTIVE, "active control point"),
    (V_ATT, "attractive velocity"),
    (V_REP, "repulsive velocity"),
    *((c, f"tendon {i + 1}") for i, c in enumerate(TENDON_COLOURS)),
)

#: A view of the 10 cm arm, its target and an obstacle crossing its middle.
INITIAL_CAMERA: Dict[str, Any] = {
    "position": (0.100, -0.240, 0.115),
    "look_at": (0.025, 0.0, 0.050),
    "up": (0.0, 0.0, 1.0),
    "fov": 0.96,
}

N_POINTS = 24  # rings along the tube
N_SIDES = 20  # vertices per ring
GHOST_SCALE = 1.2  # the ghost is drawn slightly fatter so it wraps the truth
TRAIL = 30  # measured tips kept in the trail
ARROW_SCALE = 4.0  # s: a 5 mm/s velocity is a 2 cm arrow
ARROW_MAX = 0.05  # m
GIZMO_SCALE = 0.025


def _point(p) -> Tuple[float, float, float]:
    """A position as viser takes it: a tuple of three floats."""
    return cast(Tuple[float, float, float], tuple(float(x) for x in p))


def _set_up_view(server: viser.ViserServer) -> None:
    """+z up, the initial camera, the floor grid and the base frame."""
    scene = server.scene
    scene.set_up_direction("+z")
    scene.world_axes.visible = False
    camera = server.initial_camera
    camera.position = INITIAL_CAMERA["position"]
    camera.look_at = INITIAL_CAMERA["look_at"]
    camera.up = INITIAL_CAMERA["up"]
    camera.fov = INITIAL_CAMERA["fov"]
    camera.near = 0.002
    camera.far = 20.0
    scene.add_grid(
        "/grid", width=0.3, height=0.3, cell_size=0.01, section_size=0.05, cell_color=(215, 215, 215),
        section_color=(160, 160, 160), shadow_opacity=0.0,
    )  # fmt: skip
    scene.add_frame("/base", axes_length=0.025, axes_radius=0.0012, origin_radius=0.0025)


def _arrow(scene: viser.SceneApi, name: str, color) -> viser.ArrowsHandle:
    """A hidden velocity arrow (shown and placed by :meth:`SceneView.update`)."""
    return scene.add_arrows(
        name, np.zeros((1, 2, 3)) + [[[0, 0, 0], [0, 0, 1e-4]]], color, shaft_radius=0.0012, head_radius=0.0028,
        head_length=0.006, visible=False,
    )  # fmt: skip


class SceneView:
    """Owns every scene node of the app."""

    def __init__(self, server: viser.ViserServer, actions: Actions, robot, n_psp: int, rho0: float):
        """``actions``: where a drag of a gizmo goes (its ``drag_target`` / ``drag_obstacle``)."""
        self.server = server
        self.actions = actions
        self.robot = robot
        _set_up_view(server)
        scene = server.scene
        q0 = np.asarray(robot.q0, dtype=float)
        pts = viz.backbone_points(q0, robot.d, N_POINTS)
        self._faces = viz.tube_faces(N_POINTS, N_SIDES)
        self.truth = scene.add_mesh_simple(
            "/robot/truth", viz.tube_vertices(pts, robot.radius, N_SIDES), self._faces, color=TRUTH,
            cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self.ghost = scene.add_mesh_simple(
            "/robot/estimate", viz.tube_vertices(pts, robot.radius * GHOST_SCALE, N_SIDES), self._faces,
            color=GHOST, opacity=0.35, side="double", cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self.tendons = scene.add_line_segments(
            "/robot/truth/tendons",
            self._tendon_segments(q0),
            self._tendon_colours(),
            thickness=1.5,
            thickness_units="screen",
        )
        self._n_psp = -1
        self.psp: Optional[viser.LineSegmentsHandle] = None
        self._psp_colors_key = None
        self._ensure_psp(n_psp)
        self.meas = scene.add_point_cloud(
            "/sensor/tip", np.zeros((1, 3)), MEAS, point_size=0.005, point_shape="circle", precision="float32"
        )
        self.trail = scene.add_point_cloud(
            "/sensor/trail", np.zeros((1, 3)), MEAS, point_size=0.0015, point_shape="circle", precision="float32"
        )
        self._trail: deque = deque(maxlen=TRAIL)
        self.v_att = _arrow(scene, "/robot/estimate/v_att", V_ATT)
        self.v_rep = _arrow(scene, "/robot/estimate/v_rep", V_REP)
        self.target: Optional[viser.TransformControlsHandle] = None
        self.obstacles: Dict[int, dict] = {}
        self._shell_unit = viz.sphere_wireframe(1.0)
        self.rho0 = float(rho0)

    # ---- building -------------------------------------------------------------
    def _tendon_segments(self, q) -> np.ndarray:
        lines = viz.tendon_polylines(q, self.robot.d, N_POINTS)  # (3, n, 3)
        return np.concatenate([np.stack([ln[:-1], ln[1:]], axis=1) for ln in lines])

    def _tendon_colours(self) -> np.ndarray:
        """Each tendon's segments in its own colour (:data:`~app.palette.TENDON_COLOURS`)."""
        return np.repeat(np.array(TENDON_COLOURS, np.uint8), N_POINTS - 1, axis=0)[:, None, :].repeat(2, axis=1)

    def _ensure_psp(self, n: int) -> None:
        if n == self._n_psp:
            return
        if self.psp is not None:
            self.psp.remove()
        segs = np.zeros((max(n, 1) * 32, 2, 3))
        segs[:, 1, 2] = 1e-4
        self.psp = self.server.scene.add_line_segments(
            "/robot/estimate/psp",
            segs,
            np.tile(np.array(PSP, np.uint8), (len(segs), 2, 1)),
            thickness=3.0,
            thickness_units="screen",
            visible=n > 0,
        )
        self._n_psp = n
        self._psp_colors_key = None

    def set_target(self, position, visible: bool = True) -> None:
        """Create (or move) the target gizmo."""
        if self.target is None:
            self.target = self.server.scene.add_transform_controls(
                "/target",
                scale=GIZMO_SCALE,
                disable_rotations=True,
                depth_test=False,
                opacity=0.8,
                position=tuple(position),
            )
            self.server.scene.add_icosphere(
                "/target/dot", radius=0.0025, color=TARGET, subdivisions=2, cast_shadow=False, receive_shadow=False
            )
            # the dot is hidden inside the tip once reached: a red ring around it stays visible
            self.server.scene.add_line_segments(
                "/target/ring",
                viz.rings(np.zeros((3, 3)), np.eye(3), 0.017),
                TARGET,
                thickness=3.0,
                thickness_units="screen",
            )
            actions = self.actions

            @self.target.on_update
            def _(event: viser.TransformControlsEvent) -> None:
                actions.drag_target(event.target.position, event.phase)
        else:
            self.target.position = _point(position)
        self.target.visible = visible

    def set_obstacles(self, uids: Sequence[int], positions, radii) -> None:
        """Make the obstacle gizmos match ``uids`` (new ones created, gone ones removed)."""
        keep = set(uids)
        for uid in list(self.obstacles):
            if uid not in keep:
                node = self.obstacles.pop(uid)
                node["gizmo"].remove()  # removes its children too
        for uid, p, r in zip(uids, positions, radii, strict=False):
            if uid in self.obstacles:
                continue
            scene = self.server.scene
            gizmo = scene.add_transform_controls(
                f"/obstacles/{uid}",
                scale=GIZMO_SCALE,
                disable_rotations=True,
                depth_test=False,
                opacity=0.8,
                position=_point(p),
            )
            sphere = scene.add_icosphere(
                f"/obstacles/{uid}/sphere",
                radius=float(r),
                color=OBSTACLE,
                subdivisions=3,
                cast_shadow=False,
                receive_shadow=False,
            )
            shell = scene.add_line_segments(
                f"/obstacles/{uid}/shell",
                self._shell_unit,
                SHELL,
                thickness=1.0,
                thickness_units="screen",
                scale=self.rho0,
            )

            def on_drag(event: viser.TransformControlsEvent, uid=uid, actions=self.actions) -> None:
                actions.drag_obstacle(uid, event.target.position, event.phase)

            gizmo.on_update(on_drag)
            self.obstacles[uid] = {"gizmo": gizmo, "sphere": sphere, "shell": shell}

    # ---- one tick -------------------------------------------------------------
    def update(self, tick, uids: Sequence[int], psp_xi, settings, dragging=frozenset()) -> None:
        """Assign this tick's state (call inside ``server.atomic()``)."""
        robot = self.robot
        d = robot.d
        self.truth.vertices = viz.tube_vertices(viz.backbone_points(tick.q_true, d, N_POINTS), robot.radius, N_SIDES)
        est_pts = viz.backbone_points(tick.q_est, d, N_POINTS)
        self.ghost.vertices = viz.tube_vertices(est_pts, robot.radius * GHOST_SCALE, N_SIDES)
        self.tendons.visible = settings.show_tendons
        if settings.show_tendons:
            self.tendons.points = self._tendon_segments(tick.q_true)

        # PSPs: collars around the ghost, the active one highlighted
        psp_xi = np.asarray(psp_xi, dtype=float)
        self._ensure_psp(len(psp_xi))
        if len(psp_xi):
            centres = tick.plan.psp_points
            normals = kinematics.tangent(tick.q_est, psp_xi, d)
            assert self.psp is not None  # made by _ensure_psp
            self.psp.points = viz.rings(centres, normals, robot.radius * GHOST_SCALE * 1.08)
            key = tick.plan.active_psp
            if key != self._psp_colors_key:
                colors = np.tile(np.array(PSP, np.uint8), (len(psp_xi), 32, 2, 1))
                if key is not None and 0 <= key < len(psp_xi):
                    colors[key] = PSP_ACTIVE
                self.psp.colors = colors.reshape(-1, 2, 3)
                self._psp_colors_key = key

        # the noisy tip and its trail
        if tick.tip_meas is not None:
            self._trail.append(np.asarray(tick.tip_meas, dtype=float))
            self.meas.points = np.asarray(tick.tip_meas, dtype=np.float32)[None, :]
        self.meas.visible = tick.tip_meas is not None
        if self._trail:
            self.trail.points = np.array(self._trail, dtype=np.float32)

        # velocity arrows
        show = settings.show_arrows
        pts, vis = viz.arrow_segments([tick.tip_est], [tick.plan.v_att], ARROW_SCALE, 1e-3, ARROW_MAX)
        self.v_att.visible = bool(show and vis[0])
        if self.v_att.visible:
            self.v_att.points = pts
        pts, vis = viz.arrow_segments([viz.repulsion_point(tick, d)], [tick.plan.v_rep], ARROW_SCALE, 1e-3, ARROW_MAX)
        self.v_rep.visible = bool(show and vis[0])
        if self.v_rep.visible:
            self.v_rep.points = pts

        # target and obstacles (the ones held by a browser are left alone)
        if self.target is not None:
            self.target.visible = tick.target is not None
            if tick.target is not None and "target" not in dragging:
                self.target.position = _point(tick.target)
        hit = viz.colliding_obstacles(tick, robot) if tick.collision else np.zeros(len(uids), bool)
        for uid, p, r, h in zip(uids, tick.obstacle_positions, tick.obstacle_radii, hit, strict=False):
            node = self.obstacles.get(uid)
            if node is None:
                continue
            if f"obstacle/{uid}" not in dragging:
                self._assign(node, "gizmo", "position", _point(p))
            self._assign(node, "sphere", "radius", float(r))
            self._assign(node, "sphere", "color", OBSTACLE_HIT if h else OBSTACLE)
            self._assign(node, "shell", "visible", bool(settings.show_shells))
            self._assign(node, "shell", "scale", float(settings.rho0))

    @staticmethod
    def _assign(node: dict, part: str, prop: str, value) -> None:
        """Set ``node[part].prop = value`` unless that is what was set last:
        a viser property assignment costs about as much as a message, and 64
        obstacles have five each per tick, most of them unchanged."""
        shown = node.setdefault("shown", {})
        if shown.get((part, prop)) != value:
            setattr(node[part], prop, value)
            shown[(part, prop)] = value

    def reset_trail(self) -> None:
        self._trail.clear()
