"""Packaging: the wheel holds the code and every preset; presets are found from any directory
after a plain ``pip install .`` and after an editable one."""

import json
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import json, arm_nbv
from arm_nbv.presets import preset_dir, preset_names
from arm_nbv.robot import load_robot_config
cfg = load_robot_config("ur5")
print(json.dumps({"package": arm_nbv.__file__, "robots": str(preset_dir("robots")),
                  "planners": str(preset_dir("planners")), "sim": str(preset_dir("sim")),
                  "robot_names": preset_names("robots"), "objects": preset_names("sim", "objects"),
                  "ur5_source": cfg.source}))
"""


def _venv(path: Path) -> Path:
    """A bare venv (no pip, no system site-packages) that sees this interpreter's installed
    packages, so that nothing is downloaded.

    ``--system-site-packages`` would not do: a venv's "system" site-packages are those of
    the *base* interpreter, not of the venv running the tests, and on a fresh machine the
    base has none of the dependencies. Instead the new venv reads a folder of links to the
    running interpreter's site-packages, less any installed copy of arm-nbv itself (which
    would shadow the install under test), through ``site.addsitedir`` so that the packages'
    own ``.pth`` files (cmeel's, for Pinocchio) are processed too.
    """
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True)
    python = path / "bin" / "python"
    overlay = path / "outer-site-packages"
    overlay.mkdir()
    for site_dir in dict.fromkeys(site.getsitepackages()):
        if not Path(site_dir).is_dir():
            continue
        for entry in Path(site_dir).iterdir():
            if entry.name.lower().startswith(("arm_nbv", "arm-nbv", "__editable__.arm_nbv", "__editable___arm_nbv")):
                continue
            link = overlay / entry.name
            if not link.exists():
                link.symlink_to(entry)
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                             check=True, capture_output=True, text=True).stdout.strip()
    Path(purelib, "_outer_site_packages.pth").write_text(f"import site; site.addsitedir({str(overlay)!r})\n")
    return python


def _pip(python: Path, *args: str) -> None:
    subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", *args],
                   check=True, cwd=ROOT, capture_output=True)


def _probe(python: Path, cwd: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(python), "-c", PROBE], cwd=cwd, env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _source_presets() -> set[str]:
    names = set()
    for folder in ("robots", "planners", "sim"):
        for path in (ROOT / folder).rglob("*.yaml"):
            names.add(f"arm_nbv/presets/{folder}/{path.relative_to(ROOT / folder).as_posix()}")
    return names


def _copy_sources(dest: Path) -> Path:
    """The files a build reads (pyproject, README, the folders pyproject maps), so that the
    build's scratch folders stay out of the checkout."""
    import shutil
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    folders = set(meta["tool"]["setuptools"]["package-dir"].values())
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (ROOT / name).is_file():
            shutil.copy2(ROOT / name, dest / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for folder in folders:
        shutil.copytree(ROOT / folder, dest / folder, ignore=ignore)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = _copy_sources(tmp_path_factory.mktemp("src"))
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "--no-build-isolation", "-q", "-w", str(out)],
                   cwd=src, check=True, capture_output=True)
    (whl,) = out.glob("arm_nbv-*.whl")
    return whl


def test_wheel_holds_every_module_and_preset(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "arm_nbv/presets/robots/ur5.yaml" in names
    assert any(n.startswith("arm_nbv/presets/planners/") and n.endswith(".yaml") for n in names)
    assert any(n.startswith("arm_nbv/presets/sim/objects/") and n.endswith(".yaml") for n in names)
    missing_presets = _source_presets() - names
    assert not missing_presets, f"presets left out of the wheel: {sorted(missing_presets)}"
    modules = {p.relative_to(ROOT).as_posix() for p in (ROOT / "arm_nbv").rglob("*.py") if "__pycache__" not in p.parts}
    missing_modules = modules - names
    assert not missing_modules, f"modules left out of the wheel (add their package to pyproject.toml): {sorted(missing_modules)}"
    entry = [n for n in names if n.endswith("entry_points.txt")]
    assert entry and "arm-nbv = arm_nbv.cli:main" in zipfile.ZipFile(wheel).read(entry[0]).decode()


def test_plain_install_finds_presets_from_another_directory(wheel, tmp_path):
    python = _venv(tmp_path / "venv")
    _pip(python, str(wheel))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    found = _probe(python, elsewhere)
    site = str(tmp_path / "venv")
    assert found["package"].startswith(site), found  # the installed copy, not the checkout
    for folder in ("robots", "planners", "sim"):
        assert found[folder].startswith(site) and found[folder].endswith(f"arm_nbv/presets/{folder}")
    assert {"ur5", "ur10", "panda"} <= set(found["robot_names"])
    assert "car" in found["objects"]
    assert found["ur5_source"].startswith(site)
    # The console script is installed and dispatches.
    out = subprocess.run([str(tmp_path / "venv" / "bin" / "arm-nbv"), "bench", "--help"], cwd=elsewhere,
                         capture_output=True, text=True)
    assert out.returncode == 0 and "reach" in out.stdout


def test_editable_install_uses_the_checkout(tmp_path):
    python = _venv(tmp_path / "venv")
    _pip(python, "-e", ".")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    found = _probe(python, elsewhere)
    assert Path(found["package"]).resolve() == ROOT / "arm_nbv" / "__init__.py"
    for folder in ("robots", "planners", "sim"):
        assert Path(found[folder]).resolve() == ROOT / folder
    assert Path(found["ur5_source"]).resolve() == ROOT / "robots" / "ur5.yaml"


def test_ci_runs_the_readme_test_command():
    """.ci/run runs the README's second set-up command verbatim, so that what CI proves is
    what a newcomer types."""
    readme = (ROOT / "README.md").read_text()
    commands = [line for line in readme.splitlines() if line.startswith("python3 -m venv .venv")]
    assert len(commands) == 2, commands  # the mission, and the tests
    test_command = next(c for c in commands if "pytest" in c)
    ci_lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_command in ci_lines
