"""Command-line flags from a config dataclass: help from the field docstrings, aliases,
``--config FILE.yaml`` through the strict loader, the flags given over the file."""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from arm_nbv.commands._flags import DataclassFlags, field_docstrings
from arm_nbv.errors import ArmNbvError, ConfigError


@dataclass(frozen=True)
class Inner:
    """A nested settings block."""

    width: int = 3
    """Width [px]."""


@dataclass(frozen=True)
class Settings:
    """Settings of a made-up command."""

    steps: int = 10
    """Optimisation steps; the schedule spans them."""
    rate: float = 0.5
    """Rate of the :func:`arm_nbv.nn.loss.logistic_normal_nll` term, ``0`` off; 100 % is 1."""
    items_per_batch: int = 4
    """Items per step."""
    mode: Literal["fast", "slow"] = "fast"
    """How to go."""
    names: tuple[str, ...] = ()
    """Modules to touch."""
    span: tuple[float, float] = (0.7, 1.2)
    """Lower and upper factor."""
    verbose: bool = False
    """Say more."""
    limit: int | None = None
    """At most this many, or no limit."""
    folder: Path = Path("out")
    """Where to write."""
    inner: Inner = field(default_factory=Inner)
    """Set in the YAML file only."""
    undocumented: int = 1

    def __post_init__(self):
        if self.steps < 1:
            raise ValueError(f"steps must be ≥ 1, got {self.steps}")


FLAGS = DataclassFlags(Settings, aliases={"items_per_batch": ("--batch-items", "-b")})


def _one_line_help(prog: str) -> argparse.HelpFormatter:
    return argparse.HelpFormatter(prog, width=1000, max_help_position=1000)  # each option and its help on one line


def _parser(flags: DataclassFlags = FLAGS) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cmd", formatter_class=_one_line_help)
    flags.add_to(parser)
    return parser


def _build(*argv: str, flags: DataclassFlags = FLAGS):
    return flags.build(_parser(flags).parse_args(list(argv)))


def test_field_docstrings_are_read_from_the_class_source():
    docs = field_docstrings(Settings)
    assert docs["steps"] == "Optimisation steps; the schedule spans them."
    assert docs["inner"] == "Set in the YAML file only."
    assert "undocumented" not in docs and set(docs) == {f for f in Settings.__dataclass_fields__} - {"undocumented"}


def test_help_holds_each_field_docstring_and_default():
    text = _parser().format_help()
    lines = {line.strip().split("  ")[0]: line for line in text.splitlines() if line.startswith("  -")}
    assert "Optimisation steps; the schedule spans them. (default: 10)" in lines["--steps STEPS"]
    # reST roles and literals read as plain text; a percent sign survives argparse's formatting
    assert "Rate of the logistic_normal_nll term, 0 off; 100 % is 1. (default: 0.5)" in lines["--rate RATE"]
    assert "How to go. (default: fast)" in lines["--mode {fast,slow}"]
    assert "Modules to touch. (default: none)" in lines["--names STR,..."]
    assert "(default: 0.7,1.2)" in lines["--span FLOAT,FLOAT"]
    assert "Say more. (default: off)" in lines["--verbose, --no-verbose"]
    assert "(default: None)" in lines["--limit LIMIT"] and "(default: out)" in lines["--folder FOLDER"]
    assert "--undocumented UNDOCUMENTED" in lines  # a flag without help still
    assert "--inner" not in text  # a nested dataclass is set in the YAML file
    assert "inner (a mapping of Inner fields)" in lines["--config FILE.yaml"]


def test_flags_are_typed_by_their_fields():
    assert _build() == Settings()
    s = _build("--steps", "7", "--rate", "1e-3", "--mode", "slow", "--names", "a, b", "--span", "1,2",
               "--verbose", "--limit", "5", "--folder", "runs/x")
    assert s == Settings(steps=7, rate=1e-3, mode="slow", names=("a", "b"), span=(1.0, 2.0), verbose=True, limit=5,
                         folder=Path("runs/x"))
    assert isinstance(s.span[0], float) and isinstance(s.folder, Path)
    assert _build("--names", "").names == () and _build("--verbose", "--no-verbose").verbose is False
    for bad in (["--mode", "medium"], ["--span", "1,2,3"], ["--steps", "1.5"], ["--names"]):
        with pytest.raises(SystemExit):
            _build(*bad)


def test_aliases_set_the_same_field_and_are_listed():
    assert _build("--items-per-batch", "6").items_per_batch == 6
    assert _build("--batch-items", "7").items_per_batch == 7
    assert _build("-b", "8").items_per_batch == 8
    assert "--items-per-batch ITEMS_PER_BATCH, --batch-items ITEMS_PER_BATCH, -b ITEMS_PER_BATCH" in (
        _parser().format_help())
    with pytest.raises(ValueError, match="no field item_count"):
        DataclassFlags(Settings, aliases={"item_count": ("--n",)})


def test_the_config_file_sets_fields_and_the_flags_given_override_it(tmp_path):
    path = tmp_path / "settings.yaml"
    path.write_text("steps: 20\nrate: 2\nnames: [x, y]\ninner: {width: 9}\n")
    s = _build("--config", str(path))
    assert s == Settings(steps=20, rate=2.0, names=("x", "y"), inner=Inner(width=9))
    s = _build("--config", str(path), "--steps", "30", "--batch-items", "2")
    assert (s.steps, s.items_per_batch, s.rate, s.names, s.inner.width) == (30, 2, 2.0, ("x", "y"), 9)
    # a value passed by the command itself wins over both
    args = _parser().parse_args(["--config", str(path), "--steps", "30"])
    assert FLAGS.build(args, steps=40, inner=Inner(width=1)) == Settings(steps=40, rate=2.0, names=("x", "y"),
                                                                         inner=Inner(width=1))


def test_the_config_file_is_read_strictly_naming_the_file_and_the_key(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("steps: 5\nrat: 0.1\n")
    with pytest.raises(ConfigError) as caught:
        _build("--config", str(path), "--steps", "6")
    assert (caught.value.source, caught.value.key) == (str(path), "rat")
    assert str(path) in str(caught.value) and "'rat'" in str(caught.value) and "unknown key" in str(caught.value)
    path.write_text("inner: {width: wide}\n")
    with pytest.raises(ConfigError) as caught:
        _build("--config", str(path))
    assert (caught.value.source, caught.value.key) == (str(path), "inner.width")
    with pytest.raises(ConfigError, match="cannot read file"):
        _build("--config", str(tmp_path / "missing.yaml"))


def test_settings_the_dataclass_refuses_are_a_config_error_saying_where_they_came_from(tmp_path):
    with pytest.raises(ConfigError, match="the command line: steps must be ≥ 1, got 0") as caught:
        _build("--steps", "0")
    assert isinstance(caught.value, ArmNbvError)
    path = tmp_path / "zero.yaml"
    path.write_text("steps: 0\n")
    with pytest.raises(ConfigError, match=f"^{re.escape(str(path))}: steps must be"):
        _build("--config", str(path))
    path.write_text("rate: 1.0\n")
    with pytest.raises(ConfigError, match=f"^{re.escape(str(path))} with the command line: steps must be"):
        _build("--config", str(path), "--steps", "0")


def test_exclude_prefix_and_no_config_flag():
    flags = DataclassFlags(Settings, exclude=("folder",), config_flag=None, prefix="cmd.")
    text = _parser(flags).format_help()
    assert "--cmd.steps CMD_STEPS" in text and "--folder" not in text and "--config" not in text
    assert _build("--cmd.items-per-batch", "3", flags=flags) == Settings(items_per_batch=3)
    with pytest.raises(TypeError, match="Odd.when: no command-line flag"):
        @dataclass(frozen=True)
        class Odd:
            when: dict[str, int] = field(default_factory=dict)

        _parser(DataclassFlags(Odd))
