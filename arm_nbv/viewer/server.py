"""The viser server the viewers draw into: on exactly the port asked for, z up, no fog."""

from __future__ import annotations

from ..errors import ArmNbvError

__all__ = ["PortInUseError", "start_server", "url"]


class PortInUseError(ArmNbvError):
    """The viewer's port is taken by another program.

    Attributes:
        host: The address it was to listen on.
        port: The port asked for.
    """

    def __init__(self, host: str, port: int):
        self.host = host
        self.port = port
        super().__init__(f"port {port} on {host} is in use; pass another --port (0 picks a free one)")


def start_server(host: str = "127.0.0.1", port: int = 8080):
    """A :class:`viser.ViserServer` on exactly ``host:port`` (``port`` 0: a free one).

    Raises:
        PortInUseError: ``port`` is taken (viser itself would move on to the next free one).
        ArmNbvError: ``port`` is not a port number.
    """
    import viser

    if not 0 <= int(port) <= 65535:
        raise ArmNbvError(f"port must be between 0 and 65535, got {port}")

    server = viser.ViserServer(host=host, port=port, verbose=False)
    if port != 0 and server.get_port() != port:
        server.stop()
        raise PortInUseError(host, port)
    server.scene.set_up_direction("+z")
    server.scene.configure_fog(near=50.0, far=100.0, enabled=False)  # colours as they are, at any distance
    server.scene.configure_environment_map("warehouse", environment_intensity=0.6)  # less washed-out colours
    return server


def url(server) -> str:
    """Where a browser on this machine (or at the end of an SSH port-forward) finds ``server``."""
    host = server.get_host()
    return f"http://{'localhost' if host in ('0.0.0.0', '127.0.0.1', '::', '') else host}:{server.get_port()}"
