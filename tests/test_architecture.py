"""The import rules of docs/architecture.md, checked on the package's import graph.

The graph is read from the source with :mod:`ast`, not by importing it: every ``import``
and ``from ... import`` of a module counts, at module level or inside a function (an
import deferred to a function still runs when that function does), and so do
``importlib.import_module("...")`` calls with a literal name. Importing ``a.b.c`` also
runs the ``__init__`` of ``a`` and ``a.b``; of those only the module-level code runs, so
a package's deferred imports (a module ``__getattr__`` that loads a submodule on first
use) are followed only when the package itself is what is imported.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "arm_nbv"


# ----------------------------------------------------------------------------- the graph
@dataclass(frozen=True)
class ModuleImports:
    """What one module imports: the names as written, resolved to absolute ones."""

    eager: frozenset[str]
    """Imported when the module is: module-level statements (class bodies included)."""
    deferred: frozenset[str]
    """Imported only when a function of the module runs."""
    command: bool
    """Whether the module is a command of the ``arm-nbv`` CLI: it defines both
    ``add_arguments(parser)`` and ``main(args)``, the protocol ``arm_nbv/cli.py`` calls."""


def module_sources(root: Path, package: str = PACKAGE) -> dict[str, str]:
    """``{dotted name: source}`` of every module of ``package`` under ``root``; a package's
    ``__init__.py`` under the package's own name."""
    out = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path.read_text()
    return out


def _packages(sources: dict[str, str], init_names: set[str]) -> set[str]:
    """The modules that are packages: named ``__init__`` ones, and every name with
    submodules."""
    parents = {name.rsplit(".", 1)[0] for name in sources if "." in name}
    return set(init_names) | parents


class _ImportCollector(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, known: set[str]):
        self.module, self.is_package, self.known = module, is_package, known
        self.eager: set[str] = set()
        self.deferred: set[str] = set()
        self.depth = 0
        self.top_functions: set[str] = set()

    def _add(self, names):
        (self.deferred if self.depth else self.eager).update(names)

    def _function(self, node):
        if self.depth == 0:
            self.top_functions.add(node.name)
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = _function

    def visit_Assign(self, node):  # ``add_arguments, main = settings_command("reach")`` defines them too
        if self.depth == 0:
            for target in node.targets:
                for t in (target.elts if isinstance(target, ast.Tuple) else [target]):
                    if isinstance(t, ast.Name):
                        self.top_functions.add(t.id)
        self.generic_visit(node)

    def visit_Lambda(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    def visit_Import(self, node):
        self._add(alias.name for alias in node.names)

    def visit_ImportFrom(self, node):
        if node.level:
            base = self.module.split(".")
            if not self.is_package:
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module
        names = []
        for alias in node.names:
            sub = f"{target}.{alias.name}"
            names.append(sub if sub in self.known else target)
        self._add(names)

    def visit_Call(self, node):
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
        if name == "import_module" and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str) and not node.args[0].value.startswith("."):
            self._add([node.args[0].value])
        self.generic_visit(node)


def import_graph(sources: dict[str, str], init_names: set[str] = frozenset()) -> dict[str, ModuleImports]:
    """The imports of every module in ``sources`` (``{dotted name: source}``).
    ``init_names``: modules that are packages without submodules in ``sources``."""
    known = set(sources)
    packages = _packages(sources, set(init_names))
    graph = {}
    for name, source in sources.items():
        collector = _ImportCollector(name, name in packages, known)
        collector.visit(ast.parse(source, filename=name))
        command = {"add_arguments", "main"} <= collector.top_functions
        graph[name] = ModuleImports(frozenset(collector.eager), frozenset(collector.deferred - collector.eager),
                                    command)
    return graph


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def import_chains(graph: dict[str, ModuleImports], start: str) -> dict[str, list[str]]:
    """Every module name (of the graph, or external) that importing ``start`` and running
    its functions can import, each with the chain of modules that leads to it."""
    chains: dict[str, list[str]] = {}
    done: set[tuple[str, bool]] = set()
    queue = deque([(start, True, [start])])
    for parent in _parents(start):
        queue.append((parent, False, [start, parent]))
    while queue:
        name, whole, chain = queue.popleft()
        if (name, whole) in done or (name, True) in done:
            continue
        done.add((name, whole))
        chains.setdefault(name, chain)
        info = graph.get(name)
        if info is None:  # outside the package: recorded, not followed
            continue
        for target in info.eager | (info.deferred if whole else frozenset()):
            queue.append((target, True, chain + [target]))
            for parent in _parents(target):
                queue.append((parent, False, chain + [parent]))
    return chains


# ----------------------------------------------------------------------------- the rules
def _under(*prefixes: str):
    def test(name: str, graph: dict[str, ModuleImports]) -> bool:
        return any(name == p or name.startswith(p + ".") for p in prefixes)
    return test


def _command_line(package: str):
    in_cli = _under(f"{package}.cli", f"{package}.commands")

    def test(name: str, graph: dict[str, ModuleImports]) -> bool:
        return in_cli(name, graph) or (name in graph and graph[name].command)
    return test


def _argument_parsing(package: str):
    command_line = _command_line(package)

    def test(name: str, graph: dict[str, ModuleImports]) -> bool:
        return name == "argparse" or command_line(name, graph)
    return test


@dataclass(frozen=True)
class Rule:
    text: str
    """The rule as docs/architecture.md states it."""
    sources: tuple[str, ...]
    """Packages or modules the rule is about (a package: it and every module under it)."""
    forbidden: object
    """``(name, graph) -> bool``: whether a module name may not be reached from the sources."""
    exempt: tuple[str, ...] = ()
    """Packages or modules under the sources that the rule is not about."""


def rules(package: str = PACKAGE) -> list[Rule]:
    p = package
    simulator = _under(f"{p}.sim", "pybullet")
    robot = _under(f"{p}.robot", f"{p}.reach", f"{p}.motion", f"{p}.sim",
                   "pinocchio", "coal", "example_robot_data", "ompl", "ruckig", "pybullet")
    torch = _under(f"{p}.nn", "torch")
    return [
        Rule("the scorer never imports the simulator", (f"{p}.scorer",), simulator),
        Rule("the scorer never imports the command line", (f"{p}.scorer",), _command_line(p)),
        Rule("the scorer never imports the planners", (f"{p}.scorer",), _under(f"{p}.planners")),
        Rule("the library never parses arguments", (p,), _argument_parsing(p), exempt=(f"{p}.cli", f"{p}.commands")),
        Rule("nn/ knows no robot", (f"{p}.nn",), robot),
        Rule("reach/ and motion/ need no torch", (f"{p}.reach", f"{p}.motion"), torch),
        Rule("planning geometry never comes from PyBullet", (f"{p}.reach", f"{p}.motion"), simulator),
    ]


def violations(graph: dict[str, ModuleImports], rule: Rule) -> list[str]:
    """One line per forbidden module the rule's sources reach: the chain that reaches it."""
    def under(m: str, prefixes: tuple[str, ...]) -> bool:
        return any(m == s or m.startswith(s + ".") for s in prefixes)

    starts = [m for m in graph if under(m, rule.sources) and not under(m, rule.exempt)]
    assert starts, f"no module of {rule.sources} in the graph: the rule would pass vacuously"
    found = []
    for start in starts:
        for name, chain in import_chains(graph, start).items():
            if rule.forbidden(name, graph):
                found.append(" -> ".join(chain))
    return sorted(set(found))


# ----------------------------------------------------------------------------- the tests
GRAPH = import_graph(module_sources(ROOT))


@pytest.mark.parametrize("rule", rules(), ids=lambda r: r.text)
def test_the_package_keeps_the_import_rules(rule):
    assert violations(GRAPH, rule) == []


def test_the_graph_holds_the_imports_the_rules_are_about():
    # The scorer's reach filter and the network are imported, one of them in a function:
    # a graph that missed either would find no violation anywhere.
    reached = import_chains(GRAPH, "arm_nbv.scorer")
    assert {"arm_nbv.reach", "arm_nbv.reach.filtering", "arm_nbv.nn", "torch", "arm_nbv.robot"} <= set(reached)
    assert "arm_nbv.reach" in GRAPH["arm_nbv.scorer"].deferred
    # The reach filter reaches Pinocchio through the robot; the simulator reaches both.
    assert "pinocchio" in import_chains(GRAPH, "arm_nbv.reach")
    assert {"pybullet", "arm_nbv.motion"} <= set(import_chains(GRAPH, "arm_nbv.sim.world"))
    assert GRAPH["arm_nbv.commands.run"].command and GRAPH["arm_nbv.commands.bench.reach"].command
    assert not GRAPH["arm_nbv.mission"].command and not GRAPH["arm_nbv.scorer"].command
    # The planners rank through the scorer: with the rule above, no cycle between the two.
    assert "arm_nbv.scorer" in GRAPH["arm_nbv.planners"].eager
    # Every command of the CLI is a command module of commands/; the library parses nothing.
    assert "argparse" in GRAPH["arm_nbv.commands.run"].eager and "arm_nbv.mission" in GRAPH["arm_nbv.commands.run"].eager


def _prints(source: str) -> list[int]:
    """The lines of the ``print(...)`` calls in ``source``."""
    return sorted(node.lineno for node in ast.walk(ast.parse(source))
                  if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print")


def test_only_the_command_line_prints():
    # The library logs, or hands its progress to a callback; printing is the commands'.
    library = {name: source for name, source in module_sources(ROOT).items()
               if not (name == "arm_nbv.cli" or name.startswith("arm_nbv.commands"))}
    assert "arm_nbv.mission" in library and "arm_nbv.commands.run" not in library
    assert {name: _prints(source) for name, source in library.items() if _prints(source)} == {}
    assert _prints(module_sources(ROOT)["arm_nbv.commands.run"])  # the check sees a print where there is one


# A small package that breaks every rule, each in a way the graph must see: an import in
# a function, a relative import of a sibling package, a module imported through
# ``from package import module``, importlib with a literal name, a package __init__ run
# by importing its submodule, and a command module found by its functions.
SYNTHETIC = {
    "pkg": "",
    "pkg.scorer": "from . import planners\n\ndef rank():\n    from .sim import world\n",
    "pkg.planners": "import importlib\n\ndef load():\n    return importlib.import_module('pkg.run')\n",
    "pkg.run": "import argparse\n\ndef add_arguments(parser):\n    pass\n\ndef main(args):\n    return 0\n",
    "pkg.sim": "import pybullet\n",
    "pkg.sim.world": "from ..motion import plan\n",
    "pkg.motion": "",
    "pkg.motion.plan": "from ..nn.render import Renderer\n",
    "pkg.reach": "from pkg.robot import Robot\n\ndef check():\n    import pybullet\n",
    "pkg.robot": "import pinocchio\n",
    "pkg.nn": "",
    "pkg.nn.render": "import torch\nfrom ..views import sample\n",
    "pkg.views": "def sample():\n    from pkg import reach\n",
    "pkg.commands": "",
    "pkg.commands.go": "import argparse\nfrom .. import planners\n\ndef add_arguments(parser):\n    pass\n\n"
                       "def main(args):\n    return 0\n",
}


def test_the_rules_catch_a_package_that_breaks_them():
    graph = import_graph(SYNTHETIC)
    found = {rule.text: violations(graph, rule) for rule in rules("pkg")}
    assert found == {
        "the scorer never imports the simulator": [
            "pkg.scorer -> pkg.sim", "pkg.scorer -> pkg.sim -> pybullet", "pkg.scorer -> pkg.sim.world"],
        "the scorer never imports the command line": ["pkg.scorer -> pkg.planners -> pkg.run"],
        "the scorer never imports the planners": ["pkg.scorer -> pkg.planners"],
        "the library never parses arguments": [
            "pkg.planners -> pkg.run", "pkg.planners -> pkg.run -> argparse", "pkg.run", "pkg.run -> argparse",
            "pkg.scorer -> pkg.planners -> pkg.run", "pkg.scorer -> pkg.planners -> pkg.run -> argparse"],
        "nn/ knows no robot": [
            "pkg.nn.render -> pkg.views -> pkg.reach", "pkg.nn.render -> pkg.views -> pkg.reach -> pkg.robot",
            "pkg.nn.render -> pkg.views -> pkg.reach -> pkg.robot -> pinocchio",
            "pkg.nn.render -> pkg.views -> pkg.reach -> pybullet"],
        "reach/ and motion/ need no torch": [
            "pkg.motion.plan -> pkg.nn", "pkg.motion.plan -> pkg.nn.render", "pkg.motion.plan -> pkg.nn.render -> torch"],
        "planning geometry never comes from PyBullet": [
            "pkg.motion.plan -> pkg.nn.render -> pkg.views -> pkg.reach -> pybullet", "pkg.reach -> pybullet"],
    }


def test_a_package_getattr_is_followed_only_when_the_package_is_imported():
    sources = {
        "pkg": "def __getattr__(name):\n    from .scorer import Scorer\n    return Scorer\n",
        "pkg.scorer": "import torch\n",
        "pkg.motion": "from . import config\n",
        "pkg.config": "",
        "pkg.user": "from pkg import Scorer\n",
    }
    graph = import_graph(sources)
    assert "torch" not in import_chains(graph, "pkg.motion")  # runs pkg/__init__, not its __getattr__
    assert import_chains(graph, "pkg.user")["torch"] == ["pkg.user", "pkg", "pkg.scorer", "torch"]


@pytest.mark.parametrize("imported, absent", [
    ("arm_nbv.motion, arm_nbv.reach", ["torch", "pybullet", "arm_nbv.nn", "arm_nbv.sim"]),
    ("arm_nbv.nn", ["pinocchio", "pybullet", "arm_nbv.robot", "arm_nbv.reach", "arm_nbv.motion", "arm_nbv.sim"]),
    ("arm_nbv.scorer", ["pybullet", "arm_nbv.sim", "arm_nbv.cli", "arm_nbv.commands", "arm_nbv.mission",
                        "arm_nbv.planners"]),
    ("arm_nbv.mission, arm_nbv.evaluation.planner_comparison, arm_nbv.bench.reach", ["arm_nbv.cli", "arm_nbv.commands"]),
])
def test_importing_a_stage_loads_none_of_what_it_must_not_know(imported, absent):
    # The same rules at run time: what the graph cannot see (a dependency that imports
    # torch itself) shows in sys.modules.
    code = f"import sys, {imported}\nprint(sorted(m for m in {absent!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.stdout.strip() == "[]"
