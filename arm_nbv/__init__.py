"""arm-nbv: map-less next-best-view planning for a robot arm with a wrist camera.

The importable entry point for other stacks is :class:`ReachableViewScorer`
(``from arm_nbv import ReachableViewScorer``); the pipeline stages live in their own
modules (``robot``, ``views``, ``reach``, ``motion``, ``sim``, ``nn``, ``planners``,
``mission``).
"""

from __future__ import annotations

import logging

__version__ = "0.1.0"
__all__ = ["ReachableViewScorer", "Robot", "__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())


def __getattr__(name):  # lazy: importing arm_nbv must not import torch or pybullet
    if name == "ReachableViewScorer":
        from .scorer import ReachableViewScorer

        return ReachableViewScorer
    if name == "Robot":
        from .robot import Robot

        return Robot
    raise AttributeError(f"module 'arm_nbv' has no attribute '{name}'")
