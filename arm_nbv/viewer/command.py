"""``arm-nbv view FOLDER``, and the live viewer behind ``arm-nbv run --viewer``.

The server listens on ``--host`` (127.0.0.1: this machine only) and ``--port``; from
another machine, forward the port (``ssh -L 8080:localhost:8080 HOST``) and open
``http://localhost:8080``. A run still being written is followed: new steps appear as
they finish. Ctrl-C stops the server.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

from ..errors import ArmNbvError

log = logging.getLogger(__name__)

__all__ = ["add_arguments", "main", "LiveViewer", "DEFAULT_PORT"]

DEFAULT_PORT = 8080
POLL_S = 1.0  # [s] how often a shown run directory is checked for new steps


def _require_viser() -> None:
    try:
        import viser  # noqa: F401
    except ImportError:
        raise ArmNbvError("the viewer needs viser, which is not installed: pip install \"arm-nbv[viewer]\"") from None


def _announce(server, what: str) -> None:
    from .server import url

    port = server.get_port()
    print(f"arm-nbv view: {what} at {url(server)}\n"
          f"  from another machine: ssh -L {port}:localhost:{port} HOST, then open http://localhost:{port}\n"
          f"  Ctrl-C stops it", file=sys.stderr, flush=True)


def _serve(server, viewers, poll: bool) -> None:
    """Serve until Ctrl-C (checking shown runs for new steps every :data:`POLL_S`), then stop."""
    try:
        while True:
            time.sleep(POLL_S)
            if poll:
                for v in viewers:
                    v.refresh()
    except KeyboardInterrupt:
        pass
    finally:
        for v in viewers:
            v.close()
        server.stop()


class LiveViewer:
    """The viewer of a mission being run (``arm-nbv run --viewer``).

    The server starts at once (a port in use fails before the mission writes anything);
    :meth:`attach` shows the run once its ``config.yaml`` is written, :meth:`refresh` after
    each step, and :meth:`serve_until_interrupted` keeps it up after the mission.

    Args:
        host, port: Where the server listens.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT):
        _require_viser()
        from .server import start_server

        self.server = start_server(host, port)
        self.viewer = None
        self._closed = False

    def attach(self, run_dir: str | os.PathLike) -> None:
        from .run_data import RunData
        from .mission_viewer import MissionViewer

        self.viewer = MissionViewer(self.server, RunData(run_dir), follow=True)
        _announce(self.server, f"the mission in {run_dir}")

    def refresh(self) -> int:
        return self.viewer.refresh() if self.viewer is not None else 0

    def serve_until_interrupted(self) -> None:
        print("arm-nbv run: the viewer stays up; Ctrl-C stops it", file=sys.stderr, flush=True)
        self._closed = True
        _serve(self.server, [self.viewer] if self.viewer is not None else [], poll=False)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.viewer is not None:
            self.viewer.close()
        self.server.stop()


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
    from .run_data import RunData, open_folder

    data = open_folder(args.folder)  # bad folders fail before a server starts
    _require_viser()
    from .eval_viewer import EvalViewer
    from .mission_viewer import MissionViewer
    from .server import start_server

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
    _announce(server, what)
    _serve(server, [viewer], poll=isinstance(data, RunData))
    return 0
