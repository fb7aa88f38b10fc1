"""A live 3D view of a mission in the browser (``arm-nbv view``, ``arm-nbv run --viewer``).

A `viser <https://viser.studio>`_ server replays a run directory, finished, interrupted or
still being written: the scene (object meshes, table, walls), the arm's link meshes from
its URDF moving along the executed trajectories, every step's candidates coloured by reach
reason and by utility, the views taken as camera frustums textured with their images, the
uncertainty predicted at each chosen view, and a timeline over the steps and along each
motion. For an ``arm-nbv eval planners`` output it shows one object and seed's missions
side by side, one per planner, with their PSNR curves.

The modules that read the data (:mod:`.run_data`, :mod:`.colors`, :mod:`.robot_visual`,
:mod:`.scene_meshes`) import neither viser nor the simulator; viser (the ``viewer`` extra:
``pip install "arm-nbv[viewer]"``) is imported when a server starts (:mod:`.server`) and
draws (:mod:`.mission_scene`, :mod:`.mission_viewer`, :mod:`.eval_viewer`,
:mod:`.timeline`). The viewer only reads: it never writes into the folder it shows.
"""

from __future__ import annotations

from .run_data import EvalData, NotViewableError, RunData, StepView, open_folder

__all__ = ["EvalData", "NotViewableError", "RunData", "StepView", "open_folder"]
