"""The PyBullet side of arm-nbv: scenes in a simulator, the wrist camera, execution.

``arm_nbv.sim.render`` and ``arm_nbv.sim.objects`` render scenes without a robot (the
training-data generator uses them); :class:`World` adds the arm, captures from the wrist
camera and executes trajectories.
"""

from __future__ import annotations

import os
import sys

__all__ = ["import_pybullet_quietly", "World", "Capture", "ExecutionResult", "ExecutionStatus", "Contact"]


def import_pybullet_quietly() -> None:
    """Import pybullet without the "pybullet build time: ..." line its C code writes to
    stderr on import (redirected at the file-descriptor level for the import only)."""
    if "pybullet" in sys.modules:
        return
    try:
        sys.stderr.flush()
        saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    except (OSError, ValueError):  # no real stderr (embedded interpreters): import as is
        import pybullet  # noqa: F401

        return
    try:
        os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


import_pybullet_quietly()  # before any module of this package imports it


def __getattr__(name):  # World pulls in the robot and motion modules: import it on first use
    if name in __all__[1:]:
        from . import world

        return getattr(world, name)
    raise AttributeError(f"module 'arm_nbv.sim' has no attribute '{name}'")
