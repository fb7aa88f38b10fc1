"""The viser scene graph of one mission, and where the timeline puts it.

Scene tree of one mission under its root (``/mission``, or ``/<planner>`` side by side)::

    <root>/scene/...                 object parts, furniture, checkerboards, walls
    <root>/hemisphere                where views may be (wireframe)
    <root>/robot/<link>              one frame per URDF link, moved along the trajectories
    <root>/robot/<link>/<mesh>       its visual meshes
    <root>/candidates/NNN            step NNN's candidates (point cloud, colours: .colors)
    <root>/views/NNN                 the view taken at step NNN (camera frustum, its image)
    <root>/paths/NNN                 the camera's path along step NNN's motion

The timeline shows step ``k`` at fraction ``s`` of its motion: the arm at
``trajectory_k(s · duration)``, the views taken before ``k`` (grey) and view ``k`` (red),
step ``k``'s candidates, and the paths so far.
"""

from __future__ import annotations

import logging
import math
import threading

import numpy as np

from ..errors import ArmNbvError
from ..scene import load_scene
from .colors import CURRENT_VIEW_COLOR, PATH_COLOR, VIEW_COLOR, candidate_colors, utility_range
from .pictures import inferno
from .robot_visual import RobotVisual
from .run_data import RunData
from .scene_meshes import scene_meshes

log = logging.getLogger(__name__)

__all__ = ["MissionScene"]


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(np.asarray(rotation, float)).wxyz


def _hemisphere_segments(center, radius: float, min_elevation: float) -> np.ndarray:
    """``(N, 2, 3)`` line segments of the view hemisphere's parallels and meridians."""
    segs = []
    az = np.linspace(0.0, 2.0 * math.pi, 49)
    for el in np.linspace(min_elevation, math.pi / 2, 5)[:-1]:
        p = np.stack([radius * math.cos(el) * np.cos(az), radius * math.cos(el) * np.sin(az),
                      np.full_like(az, radius * math.sin(el))], axis=1) + center
        segs.append(np.stack([p[:-1], p[1:]], axis=1))
    el = np.linspace(min_elevation, math.pi / 2, 13)
    for a in np.linspace(0.0, 2.0 * math.pi, 12, endpoint=False):
        p = np.stack([radius * np.cos(el) * math.cos(a), radius * np.cos(el) * math.sin(a), radius * np.sin(el)],
                     axis=1) + center
        segs.append(np.stack([p[:-1], p[1:]], axis=1))
    return np.concatenate(segs).astype(np.float32)


class MissionScene:
    """The scene nodes of one mission, and :meth:`show` to put it at a point of the timeline.

    Args:
        server: The viser server.
        run: The run it shows.
        root: Name of its root node.
        origin: Where [m] the run's world origin is put in the viewer's world.
        robot_visual: The arm's meshes (built from the run's robot when None).
        room: Draw the room (walls, floor); without it missions side by side do not overlap.
    """

    ROOM = ("walls", "furniture/ground", "checker/floor_light", "checker/floor_dark")
    """The scene meshes of the room."""

    def __init__(self, server, run: RunData, root: str = "/mission", origin=(0.0, 0.0, 0.0), robot_visual=None,
                 room: bool = True):
        self.server = server
        self.run = run
        self.root = root
        self._lock = threading.RLock()
        scene = server.scene
        self.root_frame = scene.add_frame(root, show_axes=False, position=np.asarray(origin, float))
        self.scene_nodes = {}
        try:
            meshes = scene_meshes(load_scene(run.scene_config))
        except ArmNbvError as exc:
            log.warning("%s: the scene cannot be loaded (%s); shown without it", run.root, exc)
            meshes = []
        for m in meshes:
            if not room and m.name in self.ROOM:
                continue
            name = f"{root}/scene/{m.name}"
            if m.textured is not None:
                self.scene_nodes[m.name] = scene.add_mesh_trimesh(name, m.textured)
            else:
                self.scene_nodes[m.name] = scene.add_mesh_simple(name, m.vertices, m.faces, color=m.rgb,
                                                                 side="double" if m.name != "walls" else "front")
        center, radius, min_el = run.hemisphere
        scene.add_line_segments(f"{root}/hemisphere", _hemisphere_segments(center, radius, min_el), (200, 200, 210),
                                thickness=0.0015)

        self.robot = robot_visual if robot_visual is not None else RobotVisual(run.robot_config)
        self.link_frames = {link: scene.add_frame(f"{root}/robot/{link}", show_axes=False) for link in self.robot.links}
        for m in self.robot.meshes:
            scene.add_mesh_simple(f"{root}/robot/{m.link}/{m.name}", m.vertices, m.faces, color=m.rgb)

        self.candidates: list = []
        self.frustums: list = []
        self.paths: list = []
        self._trajectories: dict[int, object] = {}
        self.texture = "image"
        self.utility_scale = "run"
        """Candidates' utility colours from 0 to the run's largest utility (``"run"``), or to
        their own step's (``"step"``: the ranking within a step stands out)."""
        self.vmax = 1e-3
        """Top of the uncertainty colour scale: the largest 99th percentile of the run's maps."""
        self._utility_vmax: float | None = None
        self._shown_step: int | None = None
        self.current = (0, 1.0)
        self.add_new_steps(run.steps)
        if run.steps:
            self.show(0, 0.0)

    # ----------------------------------------------------------------- building
    def _uncertainty_vmax(self) -> float:
        vals = [float(np.percentile(u, 99)) for k in range(len(self.run.steps))
                if (u := self.run.uncertainty(k)) is not None]
        return max(vals + [1e-3])

    def add_new_steps(self, new_steps) -> None:
        """Nodes for steps that have none yet (``new_steps`` must be the run's latest steps)."""
        with self._lock:
            scene = self.server.scene
            vmax = utility_range(self.run.steps)
            rescale = vmax != self._utility_vmax
            self._utility_vmax = vmax
            u_max = self._uncertainty_vmax()
            redraw = u_max != self.vmax and self.texture == "uncertainty"
            self.vmax = u_max
            w, h = self.run.image_size
            for s in new_steps:
                k = s.step
                if k < len(self.frustums):
                    continue
                pts = s.candidate_positions if len(s.candidate_positions) else np.zeros((0, 3))
                self.candidates.append(scene.add_point_cloud(
                    f"{self.root}/candidates/{k:03d}", pts.astype(np.float32), candidate_colors(s, self.utility_top(s)),
                    point_size=0.012, point_shape="circle", precision="float32", visible=False))
                T = s.camera_to_world
                self.frustums.append(scene.add_camera_frustum(
                    f"{self.root}/views/{k:03d}", fov=self.run.fov_y, aspect=w / h, scale=0.07, thickness=0.002,
                    color=VIEW_COLOR, image=self._texture(k), wxyz=_wxyz(T[:3, :3]), position=T[:3, 3], visible=False))
                path = s.camera_path
                segs = np.stack([path[:-1], path[1:]], axis=1) if len(path) > 1 else np.zeros((0, 2, 3))
                self.paths.append(scene.add_line_segments(f"{self.root}/paths/{k:03d}", segs.astype(np.float32),
                                                          PATH_COLOR, thickness=0.003, visible=False))
            if rescale and self.utility_scale == "run":  # a new largest utility: every step on the new scale
                self._recolour()
            if redraw:  # the maps' colour scale grew
                self.set_texture(self.texture)
            self._shown_step = None  # new nodes: visibility to be set on the next show

    def utility_top(self, step) -> float:
        """The utility drawn brightest for ``step``'s candidates (see :attr:`utility_scale`)."""
        return utility_range([step]) if self.utility_scale == "step" else utility_range(self.run.steps)

    def _recolour(self) -> None:
        for k, s in enumerate(self.run.steps[: len(self.candidates)]):
            self.candidates[k].colors = candidate_colors(s, self.utility_top(s))

    def set_utility_scale(self, scale: str) -> None:
        """Colour the candidates' utility on the ``"run"``'s scale or on each ``"step"``'s own."""
        if scale not in ("run", "step"):
            raise ValueError(f"utility scale must be 'run' or 'step', got {scale!r}")
        with self._lock:
            self.utility_scale = scale
            self._recolour()

    def _texture(self, k: int) -> np.ndarray:
        if self.texture == "uncertainty":
            u = self.run.uncertainty(k)
            if u is not None:
                return inferno(u, self.vmax, scale=max(1, self.run.image_size[1] // max(1, u.shape[0])))
        return self.run.image(k)

    def set_texture(self, texture: str) -> None:
        """Texture the frustums with the captured ``"image"`` or the predicted ``"uncertainty"``."""
        with self._lock:
            self.texture = texture
            for k, f in enumerate(self.frustums):
                f.image = self._texture(k)

    # ------------------------------------------------------------------ showing
    def configuration(self, k: int, s: float) -> np.ndarray:
        """The arm's joints [rad] at fraction ``s`` of step ``k``'s motion."""
        if k not in self._trajectories:
            self._trajectories[k] = self.run.trajectory(k)
        traj, st = self._trajectories[k], self.run.steps[k]
        if traj is not None:
            return traj.sample(float(np.clip(s, 0.0, 1.0)) * traj.duration)[0]
        return (1.0 - s) * st.q_start + s * st.q_final

    def show(self, k: int, s: float) -> None:
        """Put the scene at step ``k``, fraction ``s`` ∈ [0, 1] of its motion."""
        with self._lock:
            n = len(self.frustums)
            if n == 0:
                return
            k = int(np.clip(k, 0, n - 1))
            q = self.configuration(k, s)
            poses = self.robot.link_poses(q)
            with self.server.atomic():
                for link, frame in self.link_frames.items():
                    T = poses[link]
                    frame.wxyz = _wxyz(T[:3, :3])
                    frame.position = T[:3, 3]
                if k != self._shown_step:  # along a motion only the arm moves
                    for j in range(n):
                        self.candidates[j].visible = j == k
                        self.frustums[j].visible = j <= k
                        self.frustums[j].color = CURRENT_VIEW_COLOR if j == k else VIEW_COLOR
                        self.paths[j].visible = j <= k
            self._shown_step = k
            self.current = (k, float(s))

    def set_walls(self, visible: bool) -> None:
        if "walls" in self.scene_nodes:
            self.scene_nodes["walls"].visible = visible
