"""How many CPU threads torch uses: one place for every command's ``--threads``."""

from __future__ import annotations

from ..errors import ArmNbvError

__all__ = ["set_threads"]


def set_threads(threads: int | None) -> None:
    """Set torch's CPU thread count; None leaves torch's default (one per core).

    Raises:
        ArmNbvError: ``threads`` is below 1.
    """
    if threads is None:
        return
    if threads < 1:
        raise ArmNbvError(f"--threads must be at least 1, got {threads}")
    import torch

    torch.set_num_threads(int(threads))
