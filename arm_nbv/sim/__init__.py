"""The PyBullet side of arm-nbv: scenes in a simulator, the wrist camera, execution.

``arm_nbv.sim.render`` and ``arm_nbv.sim.objects`` render scenes without a robot (the
training-data generator uses them); :class:`World` adds the arm, captures from the wrist
camera and executes trajectories.
"""

from __future__ import annotations

__all__ = ["World", "Capture", "ExecutionResult", "ExecutionStatus", "Contact"]


def __getattr__(name):  # World pulls in the robot and motion modules: import it on first use
    if name in __all__:
        from . import world

        return getattr(world, name)
    raise AttributeError(f"module 'arm_nbv.sim' has no attribute '{name}'")
