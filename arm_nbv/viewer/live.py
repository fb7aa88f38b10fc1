"""Serving a viewer until Ctrl-C (``arm-nbv view``), and the live viewer of a mission being
run (``arm-nbv run --viewer``).

The server listens on a host (127.0.0.1: this machine only) and a port; from another
machine, forward the port (``ssh -L 8080:localhost:8080 HOST``) and open
``http://localhost:8080``. A run still being written is followed: new steps appear as they
finish. Where the viewer can be opened is told to an ``announce`` callback (the command
prints it on stderr), else logged.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence

from ..errors import ArmNbvError

log = logging.getLogger(__name__)

__all__ = ["LiveViewer", "DEFAULT_PORT", "require_viser", "announcement", "serve"]

DEFAULT_PORT = 8080
POLL_S = 1.0  # [s] how often a shown run directory is checked for new steps


def require_viser() -> None:
    """Raise :class:`~arm_nbv.errors.ArmNbvError` (with the install command) without viser."""
    try:
        import viser  # noqa: F401
    except ImportError:
        raise ArmNbvError("the viewer needs viser, which is not installed: pip install \"arm-nbv[viewer]\"") from None


def announcement(server, what: str) -> str:
    """Where ``what`` is shown: the address, how to reach it from another machine, how to stop it."""
    from .server import url

    port = server.get_port()
    return (f"arm-nbv view: {what} at {url(server)}\n"
            f"  from another machine: ssh -L {port}:localhost:{port} HOST, then open http://localhost:{port}\n"
            f"  Ctrl-C stops it")


def _log(text: str) -> None:
    log.info("%s", text)


def serve(server, viewers: Sequence, poll: bool) -> None:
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
        announce: Told where the viewer is, and that it stays up after the mission.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 announce: Callable[[str], None] = _log):
        require_viser()
        from .server import start_server

        self.server = start_server(host, port)
        self.viewer = None
        self.announce = announce
        self._closed = False

    def attach(self, run_dir: str | os.PathLike) -> None:
        from .run_data import RunData
        from .mission_viewer import MissionViewer

        self.viewer = MissionViewer(self.server, RunData(run_dir), follow=True)
        self.announce(announcement(self.server, f"the mission in {run_dir}"))

    def refresh(self) -> int:
        return self.viewer.refresh() if self.viewer is not None else 0

    def serve_until_interrupted(self) -> None:
        self.announce("arm-nbv run: the viewer stays up; Ctrl-C stops it")
        self._closed = True
        serve(self.server, [self.viewer] if self.viewer is not None else [], poll=False)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.viewer is not None:
            self.viewer.close()
        self.server.stop()

