"""``arm-nbv bench sim``: wrist-camera capture and trajectory execution speed in PyBullet.

In one :class:`~arm_nbv.sim.World` (DIRECT mode, TinyRenderer):

- ``capture_ms``: median wall time of ``World.capture()`` (200×200 RGB, metric depth,
  segmentation mask, pose from the link state) at reachable hemisphere views of the
  scene, found by ``reach.filter``. Captures where the arm may be in view are drawn with
  the arm (slower); their share is reported, as are the medians of both kinds and of a
  bare ``render_view`` of the scene for comparison.
- ``kinematic_exec_realtime_factor`` / ``physics_exec_realtime_factor``: simulated
  seconds per wall second of ``World.execute`` along OMPL + Ruckig trajectories between
  successive reachable views (contact checks at every 240 Hz step included; the
  pre-execution ``motion.check`` is not part of the figure), pooled over trajectories.

Wall times depend on what else runs on the machine: the CPU time of the captures and the
1-minute load average are reported beside them.

Targets: capture ≤ 20 ms; kinematic execution ≥ 20× real time, physics ≥ 2×.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from .. import motion, reach, views
from ..robot import Robot
from ._report import Report

TARGET_CAPTURE_MS = 20.0
TARGET_KINEMATIC_RTF = 20.0
TARGET_PHYSICS_RTF = 2.0


@dataclass(frozen=True)
class Settings:
    """What ``arm-nbv bench sim`` measures (one flag per field)."""

    robot: str = "ur5"
    """Robot preset."""
    object: str = "car"
    """Scene / object."""
    views: int = 30
    """Reachable views to capture at."""
    repeats: int = 3
    """Captures per view."""
    trajectories: int = 6
    """Trajectories executed per mode."""
    seed: int = 0
    """Seed of the views and plans."""


def run(opts: Settings) -> Report:
    """Time captures and executions in one world (see the module docstring)."""
    from ..sim import World  # pybullet: only when it runs
    from ..sim.render import render_view

    robot = Robot(opts.robot)
    rng = np.random.default_rng(opts.seed)
    with World(robot, opts.object, seed=opts.seed) as world:
        scene = world.scene
        obstacles = scene.obstacles
        poses = views.sample_global(scene.hemisphere, max(3 * opts.views, 10), rng)
        found = [r for r in reach.filter(robot, poses, robot.home, obstacles, rng=rng) if r.reachable]
        found = found[: opts.views]
        if len(found) < 2:
            return Report(message=f"only {len(found)} reachable views of '{opts.object}' for {opts.robot}: "
                                  "nothing to measure", exit_code=1)

        # ---------------------------------------------------------------- capture
        capture_s, capture_cpu_s, with_arm_s, without_arm_s, bare_s = [], [], [], [], []
        for r in found:
            world.set_configuration(r.q)
            in_view = world.robot_in_view()
            world.capture()  # warm caches for this view
            for _ in range(opts.repeats):
                t, c = time.perf_counter(), time.process_time()
                world.capture()
                dt = time.perf_counter() - t
                capture_cpu_s.append(time.process_time() - c)
                capture_s.append(dt)
                (with_arm_s if in_view else without_arm_s).append(dt)
                t = time.perf_counter()
                render_view(world._view_client, r.camera_to_world, world.intrinsics, world.camera.near, world.camera.far)
                bare_s.append(time.perf_counter() - t)

        # --------------------------------------------------------------- execution
        settings = motion.load_motion_settings()
        trajectories = []
        q_now = robot.home
        for r in found:
            if len(trajectories) >= opts.trajectories:
                break
            res = motion.plan(robot, q_now, r.q, obstacles, settings, rng)
            if not res.ok:
                continue
            traj = motion.time_parametrize(res.path, robot, settings, obstacles)
            if not motion.check(traj, robot, obstacles, world.settings.time_step, settings).ok:
                continue
            trajectories.append(traj)
            q_now = r.q
        rows_exec, pooled = [], {}
        for mode in ("kinematic", "physics"):
            sim_t = wall_t = 0.0
            statuses = []
            world.set_configuration(robot.home)
            for traj in trajectories:
                world.set_configuration(traj.q_start)
                out = world.execute(traj, mode=mode, verify=False)  # checked above; not timed here
                sim_t += out.simulated_time
                wall_t += out.wall_time
                statuses.append(out.status.name)
                rows_exec.append({"mode": mode, "duration_s": round(traj.duration, 3), "wall_s": round(out.wall_time, 4),
                                  "realtime_factor": out.realtime_factor, "status": out.status.name,
                                  "tracking_error_rad": out.tracking_error, "goal_error_rad": out.goal_error})
            pooled[mode] = (sim_t / wall_t if wall_t > 0 else float("nan"), statuses.count("SUCCESS"), len(statuses))

    cap_ms = float(np.median(capture_s) * 1e3)
    rows = [
        {"measure": "capture (all views)", "median_ms": cap_ms, "n": len(capture_s)},
        {"measure": "capture, CPU time of this process", "median_ms": float(np.median(capture_cpu_s) * 1e3),
         "n": len(capture_cpu_s)},
        {"measure": "capture, arm out of view", "median_ms": float(np.median(without_arm_s) * 1e3) if without_arm_s
         else float("nan"), "n": len(without_arm_s)},
        {"measure": "capture, arm may be in view", "median_ms": float(np.median(with_arm_s) * 1e3) if with_arm_s
         else float("nan"), "n": len(with_arm_s)},
        {"measure": "bare render_view of the scene", "median_ms": float(np.median(bare_s) * 1e3), "n": len(bare_s)},
    ]
    capture_title = f"wrist capture, {opts.robot} / {opts.object}, {world.intrinsics.width}×{world.intrinsics.height}"
    kin, phy = pooled["kinematic"][0], pooled["physics"][0]
    figures = {
        "capture_ms": cap_ms,
        "capture_cpu_ms": float(np.median(capture_cpu_s) * 1e3),
        "capture_with_arm_share": len(with_arm_s) / len(capture_s),
        "load_average_1min": float(os.getloadavg()[0]),
        "cpu_count": os.cpu_count(),
        "bare_render_ms": float(np.median(bare_s) * 1e3),
        "kinematic_exec_realtime_factor": kin,
        "physics_exec_realtime_factor": phy,
        "trajectories": len(trajectories),
        "kinematic_success": pooled["kinematic"][1],
        "physics_success": pooled["physics"][1],
        "capture_target_met": cap_ms <= TARGET_CAPTURE_MS,
        "kinematic_target_met": kin >= TARGET_KINEMATIC_RTF,
        "physics_target_met": phy >= TARGET_PHYSICS_RTF,
        "robot": opts.robot,
        "object": opts.object,
    }
    return Report([(capture_title, rows), (f"execution at {1 / world.settings.time_step:.0f} Hz (realtime factor = "
                                           "simulated s / wall s)", rows_exec)], figures)
