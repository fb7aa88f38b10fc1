"""``arm-nbv run``: a next-best-view mission (:class:`arm_nbv.mission.Mission`), recorded in a
run directory, or ``--resume DIR`` of an interrupted or finished one.

What the mission does is a :class:`~arm_nbv.mission.MissionConfig`: one flag per field
(``--robot``, ``--object``, ``--seed``, ``--no-gif``, ...), from ``--config FILE.yaml`` or the
defaults where no flag is given. Its planner is ``--planner`` (a preset or a planner YAML),
else the file's ``planner`` (a preset name or path, or a mapping of
:class:`~arm_nbv.planners.PlannerConfig` fields), else ``uncertainty-probes``; ``--budget``,
``--candidates``, ``--initial-views`` and the arm limits override that preset's values. A
resumed run keeps its own configuration: a flag that would change it is refused, except
``--budget`` (to extend it) and the output flags (``--gif``/``--no-gif``,
``--summary``/``--no-summary``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path
from typing import Any

from tqdm import tqdm

from .. import config as config_io
from ..errors import ConfigError, InputError, RunDirectoryError
from ..mission import STAGES, Mission, MissionConfig, MissionError, MissionSummary, StepOutcome
from ..planners import PlannerConfig, known_planners, load_planner_config
from ..recorder import RunRecorder
from ..robot import known_robots
from ..scene import known_objects
from ..validation import check_positive_int, check_seed
from ._common import interrupt_exit_code
from ._flags import DataclassFlags

MISSION = DataclassFlags(MissionConfig)
"""The flags of the mission's settings; their spellings are the field names, as they always were."""

DEFAULT_PLANNER = "uncertainty-probes"
"""The planner preset of a run that names none."""

OUTPUT_FIELDS = ("gif", "summary")
"""Fields that a resumed run takes from its flags: what it writes at the end, not what it does."""

PLANNER_FLAGS = {"budget": "--budget", "candidates": "--candidates", "initial_views": "--initial-views",
                 "max_arm_fraction": "--max-arm-fraction", "max_arm_image_fraction": "--max-arm-image-fraction"}
"""The flags that override a field of the planner preset."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = ("Photograph an object with a wrist camera, choosing each next view with an NBV\n"
                          "planner, and write a run directory: config.yaml, steps.jsonl, images/, depth/,\n"
                          "uncertainty/, trajectories/, transforms.json (instant-ngp, nerfstudio), summary.png,\n"
                          "mission.gif. Every file is complete when its step ends; Ctrl-C leaves a run that\n"
                          "--resume continues.")
    parser.epilog = ("examples:\n"
                     "  arm-nbv run --robot ur5 --object car\n"
                     "  arm-nbv run --robot panda --object teddy --planner random --budget 10 --seed 3 --out runs/t\n"
                     "  arm-nbv run --config mission.yaml --seed 4   # the file's settings, another seed\n"
                     "  arm-nbv run --resume runs/t            # continue an interrupted run\n"
                     "  arm-nbv run --resume runs/t --budget 30   # or extend a finished one")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="run directory; must not hold another run (default: "
                             "runs/<time>_<robot>_<object>_<planner>_s<seed>)")
    parser.add_argument("--resume", metavar="DIR", default=None,
                        help="continue the run in DIR with its own configuration (flags that would change it are "
                             "refused); --budget may extend it, --gif/--no-gif and --summary/--no-summary apply")
    MISSION.add_to(parser.add_argument_group("the mission (MissionConfig)"), notes={
        "robot": f"Presets: {', '.join(known_robots())}.",
        "object": f"Presets: {', '.join(known_objects())}; meshes: .obj, .stl, .ply, .off, .glb, .gltf, or .urdf.",
        "planner": "a preset name or planner YAML path, or a mapping of PlannerConfig fields; --planner wins",
    })
    planner = parser.add_argument_group("the planner (its preset, and overrides of the preset's values)")
    planner.add_argument("--planner", default=None,
                         help=f"NBV planner preset ({', '.join(known_planners())}) or a planner YAML path "
                              f"(default: the --config file's planner, else {DEFAULT_PLANNER})")
    planner.add_argument("--budget", type=int, default=None,
                         help="images in all, initial views included (default: the planner preset's, 20)")
    planner.add_argument("--candidates", type=int, default=None,
                         help="reachable candidates per planning step (default: the planner preset's, 50)")
    planner.add_argument("--initial-views", type=int, default=None,
                         help="random reachable views before planning (default: the planner preset's, 2)")
    planner.add_argument("--max-arm-fraction", type=float, default=None, metavar="F",
                         help="drop candidate views where the arm would hide more than this share of the object "
                              "(default: the planner preset's, none)")
    planner.add_argument("--max-arm-image-fraction", type=float, default=None, metavar="F",
                         help="drop candidate views where the arm would cover more than this share of the image; "
                              "0: views without the arm (default: the planner preset's, none)")
    how = parser.add_argument_group("how it runs (not part of the run's configuration)")
    how.add_argument("--gui", action="store_true", help="show the PyBullet window (needs a display)")
    how.add_argument("--device", default="cpu", help="torch device of the uncertainty network: cpu, cuda, cuda:N "
                                                     "(default: cpu)")
    how.add_argument("--backend", default=None, metavar="NAME",
                     help="runtime of the renderer's march: eager, torch, torch-compile, onnxruntime, openvino "
                          "(default: $ARM_NBV_BACKEND, else the fastest installed one that agrees with eager)")
    how.add_argument("--threads", type=int, default=None,
                     help="torch CPU threads of the network (default: torch's, one per core; on a loaded machine "
                          "1 avoids thread contention)")
    how.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    how.add_argument("--viewer", action="store_true", help="show the mission live in the browser, as 'arm-nbv view' "
                     "does (needs viser: pip install \"arm-nbv[viewer]\")")
    how.add_argument("--viewer-port", type=int, default=8080, help="port of --viewer on 127.0.0.1 (default: 8080)")


# ------------------------------------------------------------------ the configuration
def _default_out(cfg: MissionConfig) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    obj = Path(cfg.object).stem if any(sep in cfg.object for sep in "/\\") else cfg.object.replace(":", "")
    return Path("runs") / f"{stamp}_{Path(cfg.robot).stem}_{obj}_{cfg.planner.name or cfg.planner.strategy}_s{cfg.seed}"


def _planner_from_args(args: argparse.Namespace, in_file: Any = None, source: str = "") -> PlannerConfig:
    """The planner of a new run: ``--planner``, else ``in_file`` (the ``--config`` file's
    ``planner``: a preset name or path, or a mapping of fields), else the default preset;
    with the flags' overrides."""
    budget = check_positive_int(args.budget, "--budget")
    candidates = check_positive_int(args.candidates, "--candidates")
    initial = check_positive_int(args.initial_views, "--initial-views")
    overrides = {"budget": budget, "candidates": candidates, "initial_views": initial,
                 "max_arm_fraction": args.max_arm_fraction, "max_arm_image_fraction": args.max_arm_image_fraction}
    if args.planner is None and isinstance(in_file, Mapping):
        def make(**given: Any) -> PlannerConfig:
            data = {**in_file, **{k: v for k, v in given.items() if v is not None}}
            return config_io.from_dict(PlannerConfig, data, source=source, prefix="planner.")
    else:
        name = args.planner if args.planner is not None else DEFAULT_PLANNER if in_file is None else in_file
        if not isinstance(name, str):
            raise ConfigError(source, "planner", "expected a preset name or path, or a mapping of PlannerConfig "
                              f"fields, got {name!r}")

        def make(**given: Any) -> PlannerConfig:
            return load_planner_config(name, **given)
    preset = make()
    first = initial if initial is not None else preset.initial_views
    if budget is not None and budget < first:
        where = ("--initial-views" if initial is not None
                 else f"the planner preset's initial_views ({preset.source or source})")
        raise InputError("--budget", f"must be at least the {first} initial views ({where}), got {budget}")
    try:
        return make(**overrides)
    except ConfigError as exc:
        flag = next((f for k, f in (("budget", "--budget"), ("candidates", "--candidates"),
                                    ("initial_views", "--initial-views")) if k in exc.message), None)
        raise (InputError(flag, exc.message) if flag else exc) from None


def config_from_args(args: argparse.Namespace) -> MissionConfig:
    """The :class:`MissionConfig` the flags of a new run ask for: the flags given, over the
    ``--config`` file, over the defaults."""
    given = MISSION.given(args)
    if "seed" in given:
        check_seed(given["seed"])
    noise = given.get("noise_std")
    if noise is not None and not (math.isfinite(noise) and noise >= 0):
        raise InputError("--noise-std", f"a standard deviation on the 0-1 scale is >= 0, got {noise}")
    path = getattr(args, "config", None)
    in_file = config_io.load_yaml(path).get("planner") if path else None
    planner = _planner_from_args(args, in_file, str(path or ""))
    return MISSION.build(args, planner=planner)


def resumed_config(run_dir: Path, args: argparse.Namespace) -> MissionConfig:
    """The configuration of the run in ``run_dir``, with what the flags may change on
    resume (``--budget``, ``--gif``/``--no-gif``, ``--summary``/``--no-summary``); a flag
    that would change anything else is an :class:`InputError`."""
    if run_dir.exists() and not run_dir.is_dir():
        hint = f"; pass the run directory ({run_dir.parent})" if run_dir.name in ("steps.jsonl", "config.yaml") else ""
        raise InputError("--resume", f"{run_dir} is a file, not a run directory{hint}")
    if not run_dir.is_dir():
        raise InputError("--resume", f"{run_dir}: no such run directory")
    if not (run_dir / "config.yaml").is_file():
        raise InputError("--resume", f"{run_dir} is not a run of arm-nbv run (it has no config.yaml)")
    if getattr(args, "config", None):
        raise InputError("--config", f"a resumed run keeps the configuration in {run_dir / 'config.yaml'}; "
                         "drop --config")
    cfg = Mission.config_of_run(run_dir)
    if args.out is not None and Path(args.out).resolve() != run_dir.resolve():
        raise InputError("--out", f"a resumed run stays in its own directory ({run_dir}); drop --out")
    given = MISSION.given(args)
    options = {flag.field: flag.option for flag in MISSION.flags()}
    for key, value in given.items():
        flag = options[key]
        if key not in OUTPUT_FIELDS and value != getattr(cfg, key):
            raise InputError(flag, f"{value!r} conflicts with the run's config.yaml ({getattr(cfg, key)!r}): a "
                             f"resumed run keeps its configuration; drop {flag}, or start a new run with --out")
    if args.planner is not None and args.planner not in (cfg.planner.name, cfg.planner.source):
        raise InputError("--planner", f"{args.planner!r} conflicts with the run's config.yaml ({cfg.planner.name!r}): "
                         "a resumed run keeps its planner; drop --planner")
    for key, flag in PLANNER_FLAGS.items():
        value = getattr(args, key)
        if key != "budget" and value is not None and value != getattr(cfg.planner, key):
            raise InputError(flag, f"{value} conflicts with the run's config.yaml ({getattr(cfg.planner, key)}); "
                             f"drop {flag}")
    if args.budget is not None:
        budget = check_positive_int(args.budget, "--budget")
        if budget < cfg.planner.initial_views:
            raise InputError("--budget", f"must be at least the run's {cfg.planner.initial_views} initial views, "
                             f"got {budget}")
        cfg = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, budget=budget))
    return dataclasses.replace(cfg, **{k: given[k] for k in OUTPUT_FIELDS if k in given})


# ------------------------------------------------------------------------- the command
def format_summary(summary: MissionSummary) -> str:
    """What ``arm-nbv run`` prints at the end: the views taken, the stage times, the files."""
    med, tot = summary.stage_medians(), summary.stage_totals()
    new = summary.views if summary.new_steps < 0 else summary.new_steps
    if new == summary.views:
        head = f"{summary.views} views taken in {summary.wall_s:.1f} s"
    elif new == 0:
        head = (f"no new views: all {summary.views} were taken before this resume (its pictures redrawn in "
                f"{summary.wall_s:.1f} s)")
    else:
        head = f"{new} new views taken in {summary.wall_s:.1f} s, {summary.views} in all"
    lines = [f"arm-nbv run: {head} ({summary.reached_fraction * 100:.0f}% of chosen views reached)",
             f"  {'stage':<10}{'median/step [s]':>17}{'total [s]':>11}   (every step of the run)"]
    for st in STAGES:
        lines.append(f"  {st:<10}{med[st]:>17.3f}{tot[st]:>11.2f}")
    lines.append(f"  {'plan_step':<10}{med['plan_step']:>17.3f}   (sample + reach + score + motion, planned views)")
    root = summary.run_dir
    lines.append(f"results in {root}/: images/, depth/, masks/, uncertainty/, trajectories/, steps.jsonl, transforms.json"
                 + (", summary.png" if (root / "summary.png").exists() else "")
                 + (", mission.gif" if (root / "mission.gif").exists() else ""))
    return "\n".join(lines)


def _to_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def main(args: argparse.Namespace) -> int:
    from ..nn.runtime import set_threads  # torch

    set_threads(args.threads)

    if args.resume:
        run_dir = Path(args.resume)
        cfg = resumed_config(run_dir, args)
        RunRecorder.check_writable(run_dir, "--resume")
        resume = True
    else:
        cfg = config_from_args(args)
        run_dir = Path(args.out) if args.out else _default_out(cfg)
        if run_dir.exists() and not run_dir.is_dir():
            raise InputError("--out", f"{run_dir} is a file, not a directory; name a new or empty directory")
        if run_dir.is_dir() and any(run_dir.iterdir()):
            raise InputError("--out", f"{run_dir} exists and is not empty: pass --resume {run_dir} to continue that "
                             "run, or another --out")
        RunRecorder.check_writable(run_dir, "--out" if args.out else "run directory")
        resume = False
    viewer = None
    if args.viewer:  # viser is imported only here; a port in use fails before anything is written
        from ..viewer.live import LiveViewer  # viser: only with --viewer

        viewer = LiveViewer(port=args.viewer_port, announce=_to_stderr)
    from ..nn.backends import resolve_backend  # torch

    backend = resolve_backend(args.backend)  # an unknown or uninstalled one is refused before anything is written
    mission = Mission(cfg, run_dir, gui=args.gui, device=args.device, resume=resume, backend=backend)
    bar = None
    try:
        if viewer is not None:
            viewer.attach(run_dir)
        done = len(mission.steps)
        if done >= mission.budget:
            print(f"{run_dir}: all {done} views already taken; redrawing its summary", file=sys.stderr)
        bar = tqdm(total=mission.budget, initial=done, unit="view", file=sys.stderr, dynamic_ncols=True,
                   disable=args.no_progress, desc=f"{Path(cfg.robot).stem} {cfg.object} {cfg.planner.strategy}")

        def tick(o: StepOutcome) -> None:
            t = o.timings
            u = "-" if math.isnan(o.utility) else f"{o.utility:.4f}"
            bar.set_postfix_str(f"u={u} reach={t['reach_s']:.2f}s score={t['score_s']:.2f}s "
                                f"motion={t['motion_s']:.2f}s exec={t['execute_s']:.2f}s", refresh=False)
            bar.update(1)
            if viewer is not None:
                viewer.refresh()

        try:
            summary = mission.run(on_step=tick)
        except OSError as exc:
            what = f" {exc.filename}" if exc.filename else ""
            raise RunDirectoryError(run_dir, f"cannot write{what} ({exc.strerror or exc}); the "
                                    f"{len(mission.steps)} finished views are kept: make room, then "
                                    f"arm-nbv run --resume {run_dir}") from None
        bar.close()
        bar = None
    except (MissionError, RunDirectoryError):
        if bar is not None:
            bar.close()
            bar = None
        if mission.steps:  # what was taken stays inspectable
            try:
                mission.finish()
            except OSError:
                pass
        raise
    except KeyboardInterrupt as exc:
        if bar is not None:
            bar.close()
            bar = None
        print(f"\narm-nbv run: interrupted after {len(mission.steps)} finished views; continue with\n"
              f"  arm-nbv run --resume {run_dir}", file=sys.stderr)
        return interrupt_exit_code(exc)
    finally:
        if bar is not None:
            bar.close()
        mission.close()
    print(format_summary(summary))
    if viewer is not None:
        viewer.serve_until_interrupted()
    return 0
