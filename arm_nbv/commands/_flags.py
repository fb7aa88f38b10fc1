"""Command-line flags from a config dataclass: one option per field, its docstring the help.

Every config of arm-nbv is a frozen dataclass with a docstring under each field (see
:mod:`arm_nbv.config`). :class:`DataclassFlags` reads those docstrings from the class
source with :mod:`ast` (as nerfstudio's configs become their ``--help`` through tyro),
adds one ``--field-name`` option per field to a parser, and builds the dataclass back from
the parsed arguments, each value taken from the first of::

    the flags given  >  the YAML file of --config  >  the field's default

The YAML file holds fields of the dataclass and goes through the strict loader: an unknown
key or a value of the wrong type is a :class:`~arm_nbv.errors.ConfigError` that names the
file and the key. A flag's value is typed by its field: ``int``, ``float``, ``str``,
``Path``, ``bool`` (``--name`` / ``--no-name``), ``Literal`` (its values are the choices),
``X | None`` (a value of X), and tuples or lists of those (comma-separated: ``0.7,1.2``;
an empty value is the empty tuple). A field holding a nested dataclass gets no flag: it is
set in the YAML file. ``aliases`` keep the older spellings of a flag working.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import re
import textwrap
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Generic, TypeVar

from .. import config as config_io
from ..errors import ConfigError

__all__ = ["DataclassFlags", "field_docstrings"]

T = TypeVar("T")


@functools.cache
def field_docstrings(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls`` (and of its dataclass bases), read
    from the class source; a field without one, or a class whose source cannot be read, has
    none."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        node = next((n for n in ast.parse(source).body if isinstance(n, ast.ClassDef)), None)
        if node is None:
            continue
        for stmt, after in zip(node.body, node.body[1:]):
            if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                    and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                    and isinstance(after.value.value, str)):
                docs[stmt.target.id] = inspect.cleandoc(after.value.value)
    return docs


_ROLE = re.compile(r":(?:func|class|meth|attr|mod|data|obj):`~?(?:[\w.]+\.)?(\w+)`")


def _plain(doc: str) -> str:
    """A field docstring as ``--help`` prints it: reST roles and literals as plain text, one
    paragraph (argparse rewraps it), ``%`` escaped for argparse."""
    text = _ROLE.sub(r"\1", doc).replace("``", "")
    return " ".join(text.split()).replace("%", "%%")


def _show(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return ",".join(_show(v) for v in value) if value else "none"
    if isinstance(value, bool):
        return "on" if value else "off"
    return str(value)


def _scalar(tp: Any, where: str) -> Callable[[str], Any]:
    if tp in (int, float, str):
        return tp
    if tp is Path:
        return Path
    raise TypeError(f"{where}: no command-line flag for values of type {tp!r}; exclude the field")


def _sequence(item_types: list[Any], fixed: bool, where: str) -> Callable[[str], tuple]:
    parsers = [_scalar(t, where) for t in item_types]

    def parse(text: str) -> tuple:
        words = [w.strip() for w in text.split(",") if w.strip()]
        if fixed and len(words) != len(parsers):
            raise argparse.ArgumentTypeError(f"expected {len(parsers)} comma-separated values, got {text!r}")
        try:
            return tuple((parsers[i] if fixed else parsers[0])(w) for i, w in enumerate(words))
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid value {text!r}") from None
    return parse


def _option(tp: Any, where: str) -> dict[str, Any]:
    """The ``add_argument`` keywords that parse a value of type ``tp``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"{where}: no command-line flag for values of type {tp!r}; exclude the field")
        return _option(inner[0], where)
    if tp is bool:
        return {"action": argparse.BooleanOptionalAction}
    if origin is typing.Literal:
        return {"type": type(args[0]), "choices": args}
    if origin in (tuple, list):
        fixed = origin is tuple and bool(args) and args[-1] is not Ellipsis
        items = list(args) if fixed else [args[0] if args else str]
        name = ",".join(getattr(t, "__name__", str(t)).upper() for t in items)
        return {"type": _sequence(items, fixed, where), "metavar": name if fixed else f"{name},..."}
    return {"type": _scalar(tp, where)}


@dataclasses.dataclass(frozen=True)
class _Flag:
    field: str
    dest: str
    option: str


@dataclasses.dataclass(frozen=True)
class DataclassFlags(Generic[T]):
    """The flags of dataclass ``cls``: :meth:`add_to` a parser, then :meth:`build` it back.

    Example::

        FLAGS = DataclassFlags(TrainConfig, aliases={"objects_per_batch": ("--batch-objects",)})
        FLAGS.add_to(parser)            # --steps, --lr, ..., --objects-per-batch/--batch-objects, --config
        cfg = FLAGS.build(parser.parse_args())
    """

    cls: type[T]
    """The frozen config dataclass."""
    aliases: Mapping[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    """Further spellings of a field's flag, by field name (older names that keep working)."""
    exclude: tuple[str, ...] = ()
    """Fields that get no flag (set in the YAML file, or by the command itself)."""
    config_flag: str | None = "--config"
    """The option naming a YAML file of the fields; None: the command reads none."""
    prefix: str = ""
    """Put before every flag's name (``"motion."``: ``--motion.max-time``), for a command
    that takes the fields of several dataclasses with names in common."""

    def __post_init__(self):
        names = {f.name for f in dataclasses.fields(self.cls) if f.init}
        unknown = sorted((set(self.aliases) | set(self.exclude)) - names)
        if unknown:
            raise ValueError(f"{self.cls.__name__} has no field {', '.join(unknown)}")

    @property
    def _config_dest(self) -> str | None:
        return None if self.config_flag is None else self._dest(self.config_flag.lstrip("-"))

    def _dest(self, name: str) -> str:
        return re.sub(r"\W", "_", self.prefix + name)

    def flags(self) -> list[_Flag]:
        """One entry per field that has a flag, in the order of the fields."""
        hints = typing.get_type_hints(self.cls)
        out = []
        for f in dataclasses.fields(self.cls):
            if not f.init or f.name in self.exclude:
                continue
            if dataclasses.is_dataclass(hints[f.name]):
                continue
            out.append(_Flag(f.name, self._dest(f.name), f"--{self.prefix}{f.name.replace('_', '-')}"))
        return out

    def add_to(self, parser: argparse.ArgumentParser, notes: Mapping[str, str] | None = None) -> None:
        """Add ``--config`` (if any) and one option per field to ``parser`` (or an argument
        group of it); no option puts a default in the namespace, so that :meth:`build` sees
        which were given. ``notes``: by field name, help text put after the docstring (what
        only the command knows, e.g. the presets found); for a nested dataclass field, what
        ``--config`` says its key holds."""
        notes = notes or {}
        hints = typing.get_type_hints(self.cls)
        docs = field_docstrings(self.cls)
        fields = {f.name: f for f in dataclasses.fields(self.cls)}
        if self.config_flag is not None:
            nested = [f"{f.name} ({notes.get(f.name) or f'a mapping of {hints[f.name].__name__} fields'})"
                      for f in dataclasses.fields(self.cls)
                      if f.init and f.name not in self.exclude and dataclasses.is_dataclass(hints[f.name])]
            parser.add_argument(self.config_flag, dest=self._config_dest, metavar="FILE.yaml", default=None,
                                help=f"YAML file of {self.cls.__name__} fields: the keys of the options below, "
                                     f"with underscores{''.join(', and ' + n for n in nested)}; "
                                     "the options given override it")
        for flag in self.flags():
            f = fields[flag.field]
            kwargs = _option(hints[f.name], f"{self.cls.__name__}.{f.name}")
            help_text = _plain(" ".join(t for t in (docs.get(f.name, ""), notes.get(f.name, "")) if t))
            if f.default is not dataclasses.MISSING:
                help_text += f" (default: {_show(f.default)})".replace("%", "%%")
            elif f.default_factory is not dataclasses.MISSING:
                help_text += f" (default: {_show(f.default_factory())})".replace("%", "%%")
            elif self.config_flag is None:
                kwargs["required"] = True  # else the file may hold it: from_dict names it if missing
            names = [flag.option, *self.aliases.get(f.name, ())]
            parser.add_argument(*names, dest=flag.dest, default=argparse.SUPPRESS, help=help_text.strip(),
                                **kwargs)

    def given(self, args: argparse.Namespace) -> dict[str, Any]:
        """The fields set by flags on the command line, by field name."""
        return {flag.field: getattr(args, flag.dest) for flag in self.flags() if hasattr(args, flag.dest)}

    def build(self, args: argparse.Namespace, **overrides: Any) -> T:
        """The dataclass from the parsed ``args``: the flags given over the ``--config``
        file over the defaults; ``overrides`` (field values, a nested dataclass too) over
        all of them.

        Raises:
            ConfigError: an unknown key or a wrong value in the file (naming the file and
                the key), or settings that the dataclass refuses.
        """
        path = getattr(args, self._config_dest, None) if self._config_dest else None
        data = config_io.load_yaml(path) if path else {}
        given = self.given(args)
        data.update(given)
        data.update({k: config_io.to_dict(v) if dataclasses.is_dataclass(v) else v for k, v in overrides.items()})
        source = str(path) if path else "the command line"
        try:
            return config_io.from_dict(self.cls, data, source=source)
        except ConfigError as exc:
            if path and (given or overrides) and (exc.key is None or exc.key.split(".")[0] in {**given, **overrides}):
                raise ConfigError(f"{path} with the command line", exc.key, exc.message) from None
            raise
