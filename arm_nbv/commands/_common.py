"""What every command shares: how an error ends it, and how results are printed.

:func:`run_command` is the one place where an error of arm-nbv becomes the command's end:
an :class:`~arm_nbv.errors.ArmNbvError` (an :class:`~arm_nbv.validation.InputError`
included) is one line ``arm-nbv: error: MESSAGE`` on stderr and exit code 2, never a
traceback; Ctrl-C is ``arm-nbv: interrupted`` and exit code 130, SIGTERM the same with 143.

:func:`emit` prints a result table, then the figures as the last line (one JSON object),
as every benchmark and evaluation ends.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Callable, Mapping, Sequence

from ..bench._report import Report, table
from ..errors import ArmNbvError, Terminated

__all__ = ["run_command", "interrupt_exit_code", "terminate_as_interrupt", "emit", "print_report"]


def run_command(main: Callable[[argparse.Namespace], int | None], args: argparse.Namespace) -> int:
    """``main(args)``'s exit code; an error of arm-nbv, Ctrl-C or SIGTERM ends it with one
    line on stderr. While it runs, SIGTERM raises :class:`~arm_nbv.errors.Terminated` (see
    :func:`terminate_as_interrupt`); the handler before it is restored after."""
    previous = terminate_as_interrupt()
    try:
        return int(main(args) or 0)
    except ArmNbvError as exc:
        print(f"arm-nbv: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print("arm-nbv: interrupted", file=sys.stderr)
        return interrupt_exit_code(exc)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _raise_terminated(signum, frame) -> None:  # noqa: ARG001 - a signal handler's signature
    raise Terminated()


def terminate_as_interrupt():
    """Make SIGTERM raise :class:`~arm_nbv.errors.Terminated` in this process's main thread
    (by default SIGTERM ends a process at once, without its ``finally`` blocks). Returns the
    handler it replaced, for ``signal.signal(signal.SIGTERM, previous)``; outside the main
    thread, where no handler can be set, it does nothing and returns ``None``."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """130 for Ctrl-C, 143 for SIGTERM (:class:`~arm_nbv.errors.Terminated`)."""
    return exc.exit_code if isinstance(exc, Terminated) else 130


def emit(rows: Sequence[Mapping[str, object]], figures: Mapping[str, object], title: str = "") -> None:
    """Print the table, then ``figures`` as the last line (one JSON object)."""
    print(table(rows, title), flush=True)
    print(json.dumps({k: (round(v, 6) if isinstance(v, float) else v) for k, v in figures.items()}), flush=True)


def print_report(report: Report) -> int:
    """Print a benchmark's :class:`~arm_nbv.bench._report.Report` (its message, its tables with
    a blank line between, the figures as the last line); its exit code."""
    if report.message:
        print(report.message, flush=True)
    *first, (title, rows) = report.tables or [("", [])]
    for t, r in first:
        print(table(r, t) + "\n", flush=True)
    if report.figures is not None:
        emit(rows, report.figures, title)
    return report.exit_code
