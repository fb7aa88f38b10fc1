"""What a benchmark returns, and its results as a readable table (the command prints them:
:func:`arm_nbv.commands._common.print_report`)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Report:
    """A benchmark's results: tables, then the figures of the last line."""

    tables: list[tuple[str, Sequence[Mapping[str, object]]]] = field(default_factory=list)
    """``(title, rows)`` in the order they are printed; the figures follow the last one."""
    figures: Mapping[str, object] | None = None
    """The figures (one JSON object); None: nothing was measured."""
    message: str = ""
    """A line printed before the tables (why nothing was measured)."""
    exit_code: int = 0
    """The command's exit code: 1 when nothing could be measured."""


def table(rows: Sequence[Mapping[str, object]], title: str = "") -> str:
    """A fixed-width text table of ``rows`` (dicts with the same keys)."""
    if not rows:
        return title
    keys = list(rows[0].keys())
    cells = [[_fmt(r.get(k)) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = [title] if title else []
    lines.append("  ".join(k.ljust(w) for k, w in zip(keys, widths)))
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)

