"""Printing of benchmark and evaluation results: a readable table, then one JSON line."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence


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


def emit(rows: Sequence[Mapping[str, object]], figures: Mapping[str, object], title: str = "") -> None:
    """Print the table, then ``figures`` as the last line (one JSON object)."""
    print(table(rows, title), flush=True)
    print(json.dumps({k: (round(v, 6) if isinstance(v, float) else v) for k, v in figures.items()}), flush=True)
