"""One run in the browser: its scene, the timeline and the step's panel."""

from __future__ import annotations

import math

import numpy as np

from .colors import utility_range
from .mission_scene import MissionScene
from .pictures import inferno, legend_image
from .run_data import RunData
from .timeline import Timeline

__all__ = ["MissionViewer"]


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


class MissionViewer:
    """One run in the browser: :class:`MissionScene` plus the timeline and the step panel.

    Args:
        server: A viser server (:func:`.server.start_server`).
        run: The run directory.
        follow: Jump to each new step as :meth:`refresh` finds it (live missions).
    """

    def __init__(self, server, run: RunData, follow: bool = False):
        self.server = server
        self.run = run
        gui = server.gui
        self.title = gui.add_markdown(f"**{run.name}** · `{run.root}`")
        self.mission = MissionScene(server, run)
        self.timeline = Timeline(server, len(run.steps), self._on_change, self._duration, follow=follow)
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
            self.scale = gui.add_dropdown("utility colours", ("run scale", "step scale"), initial_value="run scale")
            self.scale.on_update(lambda _: self._set_scale())
            self.legend = gui.add_image(legend_image(utility_range(run.steps)), label="colours")
        self._look_at_object()

    def _look_at_object(self) -> None:
        center, radius, _ = self.run.hemisphere
        self.server.initial_camera.look_at = center
        self.server.initial_camera.position = center + np.array([-0.45, -1.55, 1.0]) * radius * 1.6
        self.server.initial_camera.up = (0.0, 0.0, 1.0)

    def _set_scale(self) -> None:
        self.mission.set_utility_scale(self.scale.value.split()[0])
        self._update_legend()

    def _update_legend(self) -> None:
        k = self.mission.current[0]
        if self.run.steps:
            self.legend.image = legend_image(self.mission.utility_top(self.run.steps[min(k, len(self.run.steps) - 1)]))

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
        return inferno(u, self.mission.vmax, scale=max(1, 200 // max(1, u.shape[0])))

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
            if self.mission.utility_scale == "step":
                self._update_legend()

    def refresh(self) -> int:
        """Show the steps finished since the last call; returns how many."""
        new = self.run.refresh()
        if new:
            self.mission.add_new_steps(new)
            self._update_legend()
            self.timeline.set_steps(len(self.run.steps))
            self._on_change(int(self.timeline.step.value), float(self.timeline.motion.value) / 100.0)
        return len(new)

    def close(self) -> None:
        self.timeline.close()
