"""Where the declarative presets (``robots/``, ``planners/``, ``sim/``) are found.

In a source checkout (and an editable install) they are the top-level folders of the
repository; a regular ``pip install .`` copies them into the package as
``arm_nbv/presets/<folder>``. Both layouts are looked up, the checkout first, so that
presets are found from any working directory.
"""

from __future__ import annotations

from pathlib import Path

from .errors import UnknownNameError

_PACKAGE_DIR = Path(__file__).resolve().parent
FOLDERS = ("robots", "planners", "sim")


def preset_dir(folder: str) -> Path:
    """Directory holding the presets of ``folder`` (one of :data:`FOLDERS`)."""
    if folder not in FOLDERS:
        raise ValueError(f"preset folder must be one of {FOLDERS}, got '{folder}'")
    checkout = _PACKAGE_DIR.parent
    candidates = [_PACKAGE_DIR / "presets" / folder]
    if (checkout / "pyproject.toml").is_file() and (checkout / "arm_nbv").is_dir():
        candidates.insert(0, checkout / folder)
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(
        f"arm-nbv's '{folder}' presets are missing: looked in {_PACKAGE_DIR.parent / folder} "
        f"and {_PACKAGE_DIR / 'presets' / folder}; reinstall the package"
    )


def preset_names(folder: str, subfolder: str = "") -> list[str]:
    """Names (file stems) of the YAML presets in ``folder/subfolder``."""
    base = preset_dir(folder) / subfolder
    return sorted(p.stem for p in base.glob("*.yaml"))


def preset_path(folder: str, name: str, kind: str, subfolder: str = "") -> Path:
    """Path of preset ``name``; raises :class:`UnknownNameError` listing the known ones."""
    path = preset_dir(folder) / subfolder / f"{name}.yaml"
    if not path.is_file():
        raise UnknownNameError(kind, name, preset_names(folder, subfolder))
    return path
