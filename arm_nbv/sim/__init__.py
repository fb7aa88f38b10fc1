"""The PyBullet side of arm-nbv: scenes in a simulator, the wrist camera, execution.

``arm_nbv.sim.render`` and ``arm_nbv.sim.objects`` render scenes without a robot (the
training-data generator uses them); :class:`World` (``sim/world.py``) adds the arm and
captures from the wrist camera; ``sim/visibility.py`` tells whether the arm can be in the
picture (numpy and the robot model, no simulator); ``sim/execution.py`` follows a
trajectory, kinematically or with physics.
"""

from __future__ import annotations

import os
import sys

from ..errors import ArmNbvError, InputError

__all__ = ["import_pybullet_quietly", "SimError", "SimInputError", "World", "Capture", "ExecutionResult", "ExecutionStatus", "Contact",
           "ExecutionSettings", "load_execution_settings", "execute", "ArmVisibility"]

_LAZY = {"World": "world", "Capture": "world", "ExecutionResult": "execution", "ExecutionStatus": "execution",
         "Contact": "execution", "ExecutionSettings": "execution", "load_execution_settings": "execution",
         "execute": "execution", "ArmVisibility": "visibility"}
"""Names imported on first use, with their module: the world pulls in the robot and motion modules."""


class SimError(ArmNbvError, ValueError):
    """The simulator was asked for something it cannot do (wrong configuration size,
    no display for a GUI, an unknown execution mode)."""


class SimInputError(SimError, InputError):
    """A value handed to the simulator is wrong (a configuration of the wrong size, an
    unknown execution mode); ``argument`` names it."""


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


def __getattr__(name):
    module = _LAZY.get(name)
    if module == "world":
        from . import world as found
    elif module == "execution":
        from . import execution as found
    elif module == "visibility":
        from . import visibility as found
    else:
        raise AttributeError(f"module 'arm_nbv.sim' has no attribute '{name}'")
    return getattr(found, name)
