"""The numbered example scripts of ``examples/`` (``arm-nbv demo N``).

The examples are short, self-contained scripts (the same ones the tests run at tiny
settings). They are looked up in the source checkout's ``examples/`` folder, or in the
copy installed with the package.
"""

from __future__ import annotations

from pathlib import Path

from .errors import ArmNbvError

_PACKAGE_DIR = Path(__file__).resolve().parent


def examples_dir() -> Path:
    """The folder of the numbered examples."""
    for candidate in (_PACKAGE_DIR.parent / "examples", _PACKAGE_DIR / "examples"):
        if candidate.is_dir() and any(candidate.glob("[0-9][0-9]_*.py")):
            return candidate
    raise ArmNbvError(f"the examples are missing: looked in {_PACKAGE_DIR.parent / 'examples'} and "
                      f"{_PACKAGE_DIR / 'examples'}; run from a source checkout or reinstall the package")


def known_examples() -> dict[int, Path]:
    """Example number → script."""
    return {int(p.name[:2]): p for p in sorted(examples_dir().glob("[0-9][0-9]_*.py"))}


def first_line(path: Path) -> str:
    """The first line of an example's docstring: what it shows."""
    text = path.read_text()
    start = text.find('"""')
    return text[start + 3:].splitlines()[0].strip() if start >= 0 else ""
