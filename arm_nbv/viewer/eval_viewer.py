"""An ``eval planners`` output in the browser: one object and seed's missions side by side."""

from __future__ import annotations

import math

import numpy as np

from .colors import utility_range
from .mission_scene import MissionScene
from .pictures import legend_image, psnr_figure
from .robot_visual import RobotVisual
from .run_data import EvalData, EvalMission, NotViewableError, RunData
from .timeline import Timeline

__all__ = ["EvalViewer"]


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
        self.timeline = Timeline(server, n, self._on_change, self._duration)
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
