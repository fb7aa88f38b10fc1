"""The viser server: a mission's (or several missions') scene graph and the timeline.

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
step ``k``'s candidates, and the paths so far. Play runs the motions at their real speed
(× the speed setting) and holds each view for a moment.
"""

from __future__ import annotations

import logging
import math
import threading

import numpy as np

from ..errors import ArmNbvError
from .colors import REACHABLE_UNSCORED, REASON_COLORS, UTILITY_COLORMAP, candidate_colors, utility_range
from .run_data import EvalData, EvalMission, RunData

log = logging.getLogger(__name__)

__all__ = ["PortInUseError", "MissionScene", "MissionViewer", "EvalViewer", "start_server", "psnr_figure", "url"]

VIEW_COLOR = (90, 90, 90)
CURRENT_VIEW_COLOR = (230, 30, 30)
PATH_COLOR = (40, 160, 60)
HOLD_S = 0.8  # [s] Play holds each captured view this long


class PortInUseError(ArmNbvError):
    """The viewer's port is taken by another program.

    Attributes:
        host: The address it was to listen on.
        port: The port asked for.
    """

    def __init__(self, host: str, port: int):
        self.host = host
        self.port = port
        super().__init__(f"port {port} on {host} is in use; pass another --port (0 picks a free one)")


def start_server(host: str = "127.0.0.1", port: int = 8080):
    """A :class:`viser.ViserServer` on exactly ``host:port`` (``port`` 0: a free one).

    Raises:
        PortInUseError: ``port`` is taken (viser itself would move on to the next free one).
        ArmNbvError: ``port`` is not a port number.
    """
    import viser

    if not 0 <= int(port) <= 65535:
        raise ArmNbvError(f"port must be between 0 and 65535, got {port}")

    server = viser.ViserServer(host=host, port=port, verbose=False)
    if port != 0 and server.get_port() != port:
        server.stop()
        raise PortInUseError(host, port)
    server.scene.set_up_direction("+z")
    server.scene.configure_fog(near=50.0, far=100.0, enabled=False)  # colours as they are, at any distance
    server.scene.configure_environment_map("warehouse", environment_intensity=0.6)  # less washed-out colours
    return server


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    import viser.transforms as vtf

    return vtf.SO3.from_matrix(np.asarray(rotation, float)).wxyz


def _inferno(u: np.ndarray, vmax: float, scale: int = 4) -> np.ndarray:
    """``(h·scale, w·scale, 3)`` uint8 of an uncertainty map on inferno over ``[0, vmax]``."""
    from matplotlib import colormaps

    rgb = colormaps["inferno"](np.clip(np.asarray(u, float) / max(vmax, 1e-9), 0.0, 1.0))[..., :3]
    rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
    return np.rint(rgb * 255.0).astype(np.uint8)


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
        from ..scene import load_scene
        from .robot_visual import RobotVisual
        from .scene_meshes import scene_meshes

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
                    f"{self.root}/candidates/{k:03d}", pts.astype(np.float32), candidate_colors(s, vmax),
                    point_size=0.012, point_shape="circle", precision="float32", visible=False))
                T = s.camera_to_world
                self.frustums.append(scene.add_camera_frustum(
                    f"{self.root}/views/{k:03d}", fov=self.run.fov_y, aspect=w / h, scale=0.07, thickness=0.002,
                    color=VIEW_COLOR, image=self._texture(k), wxyz=_wxyz(T[:3, :3]), position=T[:3, 3], visible=False))
                path = s.camera_path
                segs = np.stack([path[:-1], path[1:]], axis=1) if len(path) > 1 else np.zeros((0, 2, 3))
                self.paths.append(scene.add_line_segments(f"{self.root}/paths/{k:03d}", segs.astype(np.float32),
                                                          PATH_COLOR, thickness=0.003, visible=False))
            if rescale:  # a new largest utility: every step's colours on the new scale
                for k, s in enumerate(self.run.steps[: len(self.candidates)]):
                    self.candidates[k].colors = candidate_colors(s, vmax)
            if redraw:  # the maps' colour scale grew
                self.set_texture(self.texture)
            self._shown_step = None  # new nodes: visibility to be set on the next show

    def _texture(self, k: int) -> np.ndarray:
        if self.texture == "uncertainty":
            u = self.run.uncertainty(k)
            if u is not None:
                return _inferno(u, self.vmax, scale=max(1, self.run.image_size[1] // max(1, u.shape[0])))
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


def _step_markdown(run: RunData, k: int) -> str:
    s = run.steps[k]
    u = "–" if math.isnan(s.utility) else f"{s.utility:.4f}"
    reasons = {}
    for r in s.candidate_reasons:
        reasons[r] = reasons.get(r, 0) + 1
    lines = [f"**step {k}** of {run.budget} · {s.kind} ({s.planner})",
             f"utility **{u}** · {s.n_reachable} of {len(s.candidate_reasons)} candidates reachable"
             + "".join(f" · {name.lower().replace('_', ' ')} {c}" for name, c in reasons.items() if name != "REACHABLE"),
             f"motion {s.duration:.2f} s · camera {1000 * s.pose_error_m:.1f} mm from the view"
             + ("" if s.reached else " (**not reached**)")]
    table = ["| stage | time [s] |", "| --- | ---: |"]
    for key, v in s.timings.items():
        if key.endswith("_s") and key != "plan_step_s":
            table.append(f"| {key[:-2]} | {float(v):.3f} |")
    if "plan_step_s" in s.timings:
        table.append(f"| **plan step** | **{float(s.timings['plan_step_s']):.3f}** |")
    return "\n\n".join(lines) + "\n\n" + "\n".join(table)


def _png_to_rgb(data: bytes) -> np.ndarray:
    import cv2

    return np.ascontiguousarray(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1])


def legend_image(vmax: float, width_px: int = 300) -> np.ndarray:
    """``(H, W, 3)`` uint8: the candidates' colours (utility bar, then each reach verdict)
    and the views'."""
    import io

    from matplotlib import colormaps
    from matplotlib.figure import Figure

    entries = [("reachable, not scored", REACHABLE_UNSCORED)]
    entries += [(name.lower().replace("_", " "), c) for name, c in REASON_COLORS.items()]
    entries += [("current view", CURRENT_VIEW_COLOR), ("views before it", VIEW_COLOR), ("camera path", PATH_COLOR)]
    rows = (len(entries) + 1) // 2
    fig = Figure(figsize=(width_px / 100.0, (0.62 + 0.2 * rows)), dpi=100)
    ax = fig.add_axes((0.04, 1.0 - 0.5 / (0.62 + 0.2 * rows), 0.92, 0.16 / (0.62 + 0.2 * rows)))
    ax.imshow(colormaps[UTILITY_COLORMAP](np.linspace(0.0, 1.0, 256))[None], aspect="auto",
              extent=(0.0, vmax, 0.0, 1.0))
    ax.set_yticks([])
    ax.tick_params(labelsize=7, length=2, pad=1)
    ax.set_title("reachable candidates: utility", fontsize=7, pad=2)
    for i, (label, rgb) in enumerate(entries):
        r, c = divmod(i, 2)
        y = 1.0 - (0.62 + 0.2 * r + 0.1) / (0.62 + 0.2 * rows)
        fig.text(0.05 + 0.5 * c, y, "●", color=np.asarray(rgb) / 255.0, fontsize=9, va="center")
        fig.text(0.11 + 0.5 * c, y, label, fontsize=7, va="center")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return _png_to_rgb(buf.getvalue())


class _Timeline:
    """Step and motion sliders, Play/Pause and speed; calls ``on_change(k, s)``.

    ``duration(k)`` [s] is how long step ``k``'s motion takes, which Play runs at its real speed.
    """

    def __init__(self, server, n_steps: int, on_change, duration, follow: bool = False):
        gui = server.gui
        self.on_change = on_change
        self.duration = duration
        self.step = gui.add_slider("step", min=0, max=max(1, n_steps - 1), step=1, initial_value=0,
                                   disabled=n_steps < 2)
        self.motion = gui.add_slider("motion [%]", min=0, max=100, step=1, initial_value=0)
        self.play = gui.add_button("Play")
        self.speed = gui.add_dropdown("speed", ("0.5x", "1x", "2x", "4x"), initial_value="1x")
        self.follow = gui.add_checkbox("follow new steps", initial_value=follow)
        self.n_steps = n_steps
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._thread = None
        self.step.on_update(lambda _: self._changed())
        self.motion.on_update(lambda _: self._changed())
        self.play.on_click(lambda _: self.toggle())

    def _changed(self) -> None:
        self.on_change(int(self.step.value), float(self.motion.value) / 100.0)

    def set_steps(self, n_steps: int) -> None:
        self.n_steps = n_steps
        self.step.max = max(1, n_steps - 1)
        self.step.disabled = n_steps < 2
        if self.follow.value and n_steps:
            self.step.value = n_steps - 1
            self.motion.value = 100

    def toggle(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
            self.play.label = "Play"
            return
        if int(self.step.value) >= self.n_steps - 1 and float(self.motion.value) >= 100.0:  # at the end: again
            self.step.value = 0
            self.motion.value = 0
        self._playing.set()
        self.play.label = "Pause"
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._run, name="arm-nbv-viewer-play", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        dt = 1.0 / 30.0
        held = 0.0
        while not self._stop.is_set() and self._playing.is_set():
            k, pct = int(self.step.value), float(self.motion.value)
            speed = float(self.speed.value.rstrip("x"))
            if pct >= 100.0:
                held += dt * speed
                if held >= HOLD_S:
                    held = 0.0
                    if k + 1 >= self.n_steps:
                        self._playing.clear()
                        self.play.label = "Play"
                        break
                    self.step.value = k + 1
                    self.motion.value = 0
            else:
                self.motion.value = min(100.0, pct + 100.0 * dt * speed / max(self.duration(k), 0.2))
            self._stop.wait(dt)

    def close(self) -> None:
        self._stop.set()
        self._playing.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


class MissionViewer:
    """One run in the browser: :class:`MissionScene` plus the timeline and the step panel.

    Args:
        server: A viser server (:func:`start_server`).
        run: The run directory.
        follow: Jump to each new step as :meth:`refresh` finds it (live missions).
    """

    def __init__(self, server, run: RunData, follow: bool = False):
        self.server = server
        self.run = run
        gui = server.gui
        self.title = gui.add_markdown(f"**{run.name}** · `{run.root}`")
        self.mission = MissionScene(server, run)
        self.timeline = _Timeline(server, len(run.steps), self._on_change, self._duration, follow=follow)
        with gui.add_folder("step"):
            self.info = gui.add_markdown(self._info(0))
            blank = np.zeros((8, 8, 3), np.uint8)
            self.image = gui.add_image(self._image(0) if run.steps else blank, label="captured image")
            self.uncertainty = gui.add_image(self._uncertainty(0) if run.steps else blank,
                                             label="uncertainty predicted there before the capture")
        with gui.add_folder("display"):
            self.texture = gui.add_dropdown("frustum texture", ("image", "uncertainty"), initial_value="image")
            self.texture.on_update(lambda _: self.mission.set_texture(self.texture.value))
            self.walls = gui.add_checkbox("walls", initial_value=True)
            self.walls.on_update(lambda _: self.mission.set_walls(self.walls.value))
            self.legend = gui.add_image(legend_image(utility_range(run.steps)), label="colours")
        self._look_at_object()

    def _look_at_object(self) -> None:
        center, radius, _ = self.run.hemisphere
        self.server.initial_camera.look_at = center
        self.server.initial_camera.position = center + np.array([-0.45, -1.55, 1.0]) * radius * 1.6
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    def _duration(self, k: int) -> float:
        return self.run.steps[k].duration if k < len(self.run.steps) else 1.0

    def _info(self, k: int) -> str:
        if not self.run.steps:
            return "no finished step yet"
        return _step_markdown(self.run, k)

    def _image(self, k: int) -> np.ndarray:
        return self.run.image(k)

    def _uncertainty(self, k: int) -> np.ndarray:
        u = self.run.uncertainty(k)
        if u is None:
            h, w = self.run.image_size
            return np.full((8, max(8, 8 * w // max(h, 1)), 3), 40, np.uint8)
        return _inferno(u, self.mission.vmax, scale=max(1, 200 // max(1, u.shape[0])))

    def _on_change(self, k: int, s: float) -> None:
        if not self.run.steps:
            return
        k = int(np.clip(k, 0, len(self.run.steps) - 1))
        previous = self.mission.current[0]
        self.mission.show(k, s)
        if k != previous or self.info.content == "no finished step yet":
            self.info.content = self._info(k)
            self.image.image = self._image(k)
            self.uncertainty.image = self._uncertainty(k)

    def refresh(self) -> int:
        """Show the steps finished since the last call; returns how many."""
        new = self.run.refresh()
        if new:
            self.mission.add_new_steps(new)
            self.legend.image = legend_image(utility_range(self.run.steps))
            self.timeline.set_steps(len(self.run.steps))
            self._on_change(int(self.timeline.step.value), float(self.timeline.motion.value) / 100.0)
        return len(new)

    def close(self) -> None:
        self.timeline.close()


class EvalViewer:
    """The missions of one object and seed of an ``eval planners`` output, side by side.

    Args:
        server: A viser server.
        data: The evaluation output.
        object, seed, robot: Which missions (the first of each when None).

    Raises:
        NotViewableError: no such missions, or their run directories were not kept.
    """

    def __init__(self, server, data: EvalData, object: str | None = None, seed: int | None = None,
                 robot: str | None = None):
        from .robot_visual import RobotVisual
        from .run_data import NotViewableError

        self.server = server
        self.data = data
        self.missions: list[EvalMission] = data.select(object, seed, robot)
        lacking = [m.id for m in self.missions if m.run_dir is None]
        if lacking:
            raise NotViewableError(data.root, f"the run directories of {', '.join(lacking)} were not kept under runs/: "
                                   "rerun 'arm-nbv eval planners' with --keep-runs (the results are reused, "
                                   "only these missions run again after removing their results/*.json)")
        self.runs = [RunData(m.run_dir) for m in self.missions]
        gui = server.gui
        m0 = self.missions[0]
        gui.add_markdown(f"**{m0.object}** · {m0.robot} · seed {m0.seed} · `{data.root}`")
        table = self.runs[0].scene_config.table
        spacing = (table.size[1] if table is not None else 1.0) + 0.5  # [m] tables side by side along y
        visual = RobotVisual(self.runs[0].robot_config)
        self.scenes = []
        for i, (m, run) in enumerate(zip(self.missions, self.runs)):
            origin = np.array([0.0, (i - (len(self.runs) - 1) / 2.0) * spacing, 0.0])
            root = "/" + "".join(c if c.isalnum() else "_" for c in m.planner)
            same_robot = run.config["robot"] == self.runs[0].config["robot"]
            self.scenes.append(MissionScene(server, run, root=root, origin=origin,
                                            robot_visual=visual if same_robot else None, room=False))
            center, radius, _ = run.hemisphere
            server.scene.add_label(f"{root}/label", m.planner, position=center + np.array([0.0, 0.0, 1.4 * radius]),
                                   font_screen_scale=1.4)
        floor_z = float(self.runs[0].scene_config.ground.z)
        span = spacing * len(self.runs) + 1.0
        server.scene.add_grid("/floor", width=3.0, height=span, position=(0.4, 0.0, floor_z), cell_size=0.25,
                              section_size=1.0)
        n = max(len(r.steps) for r in self.runs)
        self.timeline = _Timeline(server, n, self._on_change, self._duration)
        with gui.add_folder("PSNR"):
            self.plot = gui.add_image(psnr_figure(self.missions), label="test views rendered from the views so far")
        with gui.add_folder("step"):
            self.info = gui.add_markdown(self._info(0))
        with gui.add_folder("display"):
            gui.add_image(legend_image(max(utility_range(r.steps) for r in self.runs)), label="colours")
        center, radius, _ = self.runs[0].hemisphere
        look = np.array([center[0], 0.0, center[2]])  # the middle of the row
        direction = np.array([-1.0, -0.3, 0.7]) / np.linalg.norm([-1.0, -0.3, 0.7])
        server.initial_camera.look_at = look
        server.initial_camera.position = look + direction * (0.8 * spacing * (len(self.runs) - 1) + 1.5)
        server.initial_camera.up = (0.0, 0.0, 1.0)

    def _info(self, k: int) -> str:
        out = []
        for m, run in zip(self.missions, self.runs):
            if k < len(run.steps):
                s = run.steps[k]
                u = "–" if math.isnan(s.utility) else f"{s.utility:.4f}"
                score = s.candidate_scores[s.chosen] if 0 <= s.chosen < len(s.candidate_scores) else float("nan")
                out.append(f"**{m.planner}**: step {k} ({s.kind}), utility {u}, score {s.score_name} "
                           f"{score:.4f}, {s.n_reachable}/{len(s.candidate_reasons)} reachable, "
                           f"plan step {float(s.timings.get('plan_step_s', float('nan'))):.2f} s")
            n = k + 1
            if n in m.n_views:
                i = m.n_views.index(n)
                out[-1] += f", PSNR after {n} views **{m.psnr_mean[i]:.2f} dB**"
        return "\n\n".join(out)

    def _duration(self, k: int) -> float:
        return max((r.steps[k].duration for r in self.runs if k < len(r.steps)), default=1.0)

    def _on_change(self, k: int, s: float) -> None:
        for sc in self.scenes:
            sc.show(min(k, len(sc.frustums) - 1), s if k < len(sc.frustums) else 1.0)
        self.info.content = self._info(k)

    def close(self) -> None:
        self.timeline.close()


def psnr_figure(missions: list[EvalMission], width_px: int = 420) -> np.ndarray:
    """``(H, W, 3)`` uint8: PSNR against the number of views, one line per mission
    (mean ± std over the test views)."""
    import io

    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_px / 100.0, 0.62 * width_px / 100.0), dpi=100)
    ax = fig.add_subplot()
    for m in missions:
        x = np.array(m.n_views)
        mean, std = m.psnr_mean, m.psnr_std
        (line,) = ax.plot(x, mean, marker="o", ms=3, label=m.planner)
        ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.15, linewidth=0)
    ax.set_xticks(sorted({n for m in missions for n in m.n_views}))
    ax.set_xlabel("views")
    ax.set_ylabel("PSNR [dB]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return _png_to_rgb(buf.getvalue())


def url(server) -> str:
    """Where a browser on this machine (or at the end of an SSH port-forward) finds ``server``."""
    host = server.get_host()
    return f"http://{'localhost' if host in ('0.0.0.0', '127.0.0.1', '::', '') else host}:{server.get_port()}"
