"""Where the declarative presets (``robots/``, ``planners/``, ``sim/``) are found, and the
one loader of every kind of preset.

In a source checkout (and an editable install) they are the top-level folders of the
repository; a regular ``pip install .`` copies them into the package as
``arm_nbv/presets/<folder>``. Both layouts are looked up, the checkout first, so that
presets are found from any working directory.

A preset is of a *kind* (:data:`KINDS`: ``planner``, ``motion settings``, ``robot``,
``object``, ``camera``, ``execution``); :func:`resolve_preset` turns a name or a path into
the file, and an unknown name into an :class:`~arm_nbv.errors.UnknownNameError` that lists
the known ones; :func:`load_preset` reads it strictly into its dataclass, overrides
winning over the file's keys.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from . import config as config_io
from .errors import UnknownNameError

T = TypeVar("T")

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


# ------------------------------------------------------------------- kinds of preset
@dataclass(frozen=True)
class PresetKind:
    """Where the presets of one kind are, and which of the files there are presets of it."""

    folder: str
    """One of :data:`FOLDERS`."""
    subfolder: str = ""
    default: str | None = None
    """The name loaded when none is given."""
    only: tuple[str, ...] = ()
    """The names of this kind, when the folder holds presets of other kinds too."""
    exclude: tuple[str, ...] = ()
    """Files of the folder that are not presets of this kind (with why, for the error)."""
    exclude_hint: str = ""
    extra_known: tuple[str, ...] = ()
    """Names listed as known beyond the files (patterns resolved by the kind's loader)."""


KINDS: dict[str, PresetKind] = {
    "planner": PresetKind("planners", exclude=("motion",),
                          exclude_hint="'motion' holds the motion-planning settings"),
    "motion settings": PresetKind("planners", default="motion"),
    "robot": PresetKind("robots"),
    "object": PresetKind("sim", "objects", exclude=("random",), extra_known=("random:000–random:999",)),
    "camera": PresetKind("sim", default="camera", only=("camera",)),
    "execution": PresetKind("sim", default="world", only=("world",)),
}
"""Every kind of preset: ``{kind: PresetKind}``."""

YAML_SUFFIXES = (".yaml", ".yml")


def _kind(kind: str) -> PresetKind:
    if kind not in KINDS:
        raise ValueError(f"preset kind must be one of {sorted(KINDS)}, got '{kind}'")
    return KINDS[kind]


def known_presets(kind: str) -> list[str]:
    """The names of the presets of ``kind`` (and, for objects, the ``random:NNN`` pattern)."""
    k = _kind(kind)
    names = [n for n in preset_names(k.folder, k.subfolder) if n not in k.exclude and (not k.only or n in k.only)]
    return names + list(k.extra_known)


def resolve_preset(kind: str, name_or_path: str | os.PathLike | None = None, hint: str = "") -> Path:
    """The file of a preset of ``kind``: a path ending in ``.yaml``/``.yml`` as given, else
    the preset of that name (the kind's default when ``None``).

    Raises:
        UnknownNameError: no preset of ``kind`` has that name; it lists the known ones
            (``hint`` is added to the message).
    """
    k = _kind(kind)
    if name_or_path is None:
        if k.default is None:
            raise UnknownNameError(kind, "", known_presets(kind), hint)
        name_or_path = k.default
    path = Path(name_or_path)
    if path.suffix.lower() in YAML_SUFFIXES:
        return path
    name = str(name_or_path)
    if name in k.exclude:
        raise UnknownNameError(kind, name, known_presets(kind), k.exclude_hint or hint)
    path = preset_dir(k.folder) / k.subfolder / f"{name}.yaml"
    if (k.only and name not in k.only) or not path.is_file():
        raise UnknownNameError(kind, name, known_presets(kind), hint)
    return path


def load_preset(cls: type[T], kind: str, name_or_path: str | os.PathLike | None = None,
                overrides: dict[str, Any] | None = None, *, name_key: str | None = None,
                source_key: str | None = "source") -> T:
    """Load the preset ``name_or_path`` of ``kind`` (:func:`resolve_preset`) strictly into
    dataclass ``cls`` (:func:`arm_nbv.config.from_dict`); keys of ``overrides`` replace the
    file's and are checked like them. ``name_key``: a field that defaults to the file's
    stem; ``source_key``: a field set to the file's path."""
    path = resolve_preset(kind, name_or_path)
    data = config_io.load_yaml(path)
    if name_key is not None:
        data.setdefault(name_key, path.stem)
    data.update(overrides or {})
    if source_key is not None:
        data[source_key] = str(path)
    return config_io.from_dict(cls, data, source=str(path))
