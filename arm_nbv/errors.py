"""The exception hierarchy of arm-nbv.

Every error the library raises on purpose derives from :class:`ArmNbvError`, carries the
data that explains it, and says what would be right. Expected outcomes of planning
(a view is unreachable, no path was found in time) are *values*, not exceptions: see
``reach.ReachResult`` and ``motion.PlanResult``.
"""

from __future__ import annotations

from collections.abc import Iterable


class ArmNbvError(Exception):
    """Root of every error raised by arm-nbv on purpose."""


class ConfigError(ArmNbvError, ValueError):
    """A YAML preset or a config value is wrong.

    Attributes:
        source: The file (or other origin) the value came from.
        key: Dotted path of the offending key, or ``None`` for the whole document.
        message: What is wrong and what would be right.
    """

    def __init__(self, source: str, key: str | None, message: str):
        self.source = source
        self.key = key
        self.message = message
        where = f"{source}" + (f", key '{key}'" if key else "")
        super().__init__(f"{where}: {message}")


class UnknownNameError(ArmNbvError, KeyError):
    """A named preset (robot, object, planner, ...) does not exist.

    Attributes:
        kind: What was looked up ("robot", "object", ...).
        name: The name asked for.
        known: The names that exist.
    """

    def __init__(self, kind: str, name: str, known: Iterable[str], hint: str = ""):
        self.kind = kind
        self.name = name
        self.known = sorted(known)
        self.hint = hint
        super().__init__(name)

    def __str__(self) -> str:
        msg = f"unknown {self.kind} '{self.name}'; known {self.kind}s: {', '.join(self.known) or '(none)'}"
        return msg + (f". {self.hint}" if self.hint else "")


class AssetError(ArmNbvError, ValueError):
    """A mesh, URDF or image file is missing, empty or unreadable.

    Attributes:
        path: The file.
        reason: What is wrong with it.
    """

    def __init__(self, path: str, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class TrajectoryRejected(ArmNbvError):
    """Execution refused a trajectory that failed ``motion.check``.

    Attributes:
        report: The failing ``motion.CheckReport``.
    """

    def __init__(self, report):
        self.report = report
        super().__init__(f"trajectory failed its pre-execution check: {report.summary()}")


class CheckpointError(ArmNbvError):
    """A model checkpoint is missing or does not hold what arm-nbv writes."""


class InputError(ArmNbvError, ValueError):
    """An argument given to arm-nbv (a command-line flag, a function argument) is wrong.

    Attributes:
        argument: The argument's name (``--seed``, ``candidate_poses``, ...).
        message: What is wrong and, where it can be told, what would be right.
    """

    def __init__(self, argument: str, message: str):
        self.argument = argument
        self.message = message
        super().__init__(f"{argument}: {message}")


class RunDirectoryError(ArmNbvError):
    """A run directory cannot be written, or what it holds is not a consistent run.

    Attributes:
        path: The directory or the file in it.
        reason: What is wrong with it.
    """

    def __init__(self, path, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler, ``timeout``, ``kill``), raised as an interrupt: whatever cleans
    up after Ctrl-C (a run's resume hint, a temporary folder's removal) runs for it too."""

    exit_code = 143  # 128 + SIGTERM, as a shell reports a process that SIGTERM ended

