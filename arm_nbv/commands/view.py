"""``arm-nbv view FOLDER``: a run directory, or an ``eval planners`` output, in the browser
(:mod:`arm_nbv.viewer`), served until Ctrl-C.

The server listens on ``--host`` (127.0.0.1: this machine only) and ``--port``; where to
open it is printed on stderr. A run still being written is followed: new steps appear as
they finish.
"""

from __future__ import annotations

import argparse
import sys

from ..viewer.live import DEFAULT_PORT, announcement, require_viser, serve
from ..viewer.run_data import RunData, open_folder


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = ("Show a run directory (arm-nbv run) in the browser: the scene, the arm moving along its\n"
                          "trajectories, each step's candidates and the views taken, with a timeline; or an\n"
                          "'eval planners' output: one object and seed's missions side by side with their PSNR\n"
                          "curves (needs --keep-runs). Nothing is written into the folder.")
    parser.epilog = ("examples:\n"
                     "  arm-nbv view runs/demo\n"
                     "  arm-nbv view runs/eval_planners --object car --seed 1 --port 8081\n"
                     "  ssh -L 8080:localhost:8080 HOST   # then open http://localhost:8080 here")
    parser.add_argument("folder", metavar="FOLDER", help="a run directory or an 'eval planners' output folder")
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to listen on (default: 127.0.0.1, this machine only; 0.0.0.0 for every "
                             "interface)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"port (default: {DEFAULT_PORT}; 0: a free one)")
    parser.add_argument("--object", default=None, help="evaluation output: the object shown (default: the first)")
    parser.add_argument("--seed", type=int, default=None, help="evaluation output: the seed shown (default: the first)")
    parser.add_argument("--robot", default=None, help="evaluation output: the robot shown (default: the first)")


def main(args: argparse.Namespace) -> int:
    data = open_folder(args.folder)  # bad folders fail before a server starts
    require_viser()
    from ..viewer.eval_viewer import EvalViewer  # viser, with the two below: only when a viewer starts
    from ..viewer.mission_viewer import MissionViewer
    from ..viewer.server import start_server

    server = start_server(args.host, args.port)
    try:
        if isinstance(data, RunData):
            viewer = MissionViewer(server, data, follow=len(data.steps) < data.budget)
            what = f"{data.name} ({len(data.steps)} of {data.budget} views)"
        else:
            viewer = EvalViewer(server, data, args.object, args.seed, args.robot)
            what = f"{len(viewer.missions)} missions of {viewer.missions[0].object}, seed {viewer.missions[0].seed}"
    except BaseException:
        server.stop()
        raise
    print(announcement(server, what), file=sys.stderr, flush=True)
    serve(server, [viewer], poll=isinstance(data, RunData))
    return 0
