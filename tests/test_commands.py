"""The command modules: one error shape for every command, a benchmark's report printed as
tables then one JSON line, and ``arm-nbv run``'s settings from MissionConfig's flags and
``--config FILE.yaml`` (without running a mission)."""

from __future__ import annotations

import argparse

import pytest
import yaml

from arm_nbv import cli
from arm_nbv.bench._report import Report
from arm_nbv.commands import run as run_command_module
from arm_nbv.commands._common import print_report, run_command
from arm_nbv.errors import ConfigError, InputError, Terminated, UnknownNameError


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize("error, line, code", [
    (InputError("--budget", "must be an integer >= 1, got 0"), "arm-nbv: error: --budget: must be an integer >= 1, got 0", 2),
    (ConfigError("a.yaml", "seed", "expected an integer, got 'x'"),
     "arm-nbv: error: a.yaml, key 'seed': expected an integer, got 'x'", 2),
    (UnknownNameError("robot", "ur55", ["panda", "ur5"]), "arm-nbv: error: unknown robot 'ur55'; known robots: panda, ur5", 2),
    (KeyboardInterrupt(), "arm-nbv: interrupted", 130),
    (Terminated(), "arm-nbv: interrupted", 143),
])
def test_every_error_of_a_command_ends_it_with_one_line_and_its_exit_code(error, line, code, capsys):
    def main(args):
        print("started")
        raise error

    assert run_command(main, argparse.Namespace()) == code
    out = capsys.readouterr()
    assert out.err == line + "\n" and out.out == "started\n"


def test_sigterm_raises_an_interrupt_only_while_a_command_runs():
    import signal

    def before(signum, frame):
        pass

    during = []
    previous = signal.signal(signal.SIGTERM, before)
    try:
        assert run_command(lambda args: during.append(signal.getsignal(signal.SIGTERM)), argparse.Namespace()) == 0
        with pytest.raises(ZeroDivisionError):
            run_command(lambda args: 1 / 0, argparse.Namespace())
        assert signal.getsignal(signal.SIGTERM) is before  # restored, after an escaping error too
    finally:
        signal.signal(signal.SIGTERM, previous)
    (handler,) = during
    with pytest.raises(Terminated):
        handler(signal.SIGTERM, None)


def test_a_command_returns_its_own_exit_code_and_other_exceptions_pass(capsys):
    assert run_command(lambda args: 1, argparse.Namespace()) == 1
    assert run_command(lambda args: None, argparse.Namespace()) == 0
    with pytest.raises(ZeroDivisionError):  # a bug is a traceback, not a refused command
        run_command(lambda args: 1 / 0, argparse.Namespace())
    assert capsys.readouterr().err == ""


def test_the_cli_ends_a_refused_command_through_the_same_helper(tmp_path, capsys):
    assert cli.main(["view", str(tmp_path / "nothing"), "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("arm-nbv: error: ") and len(err.splitlines()) == 1 and str(tmp_path / "nothing") in err


# ----------------------------------------------------------------------------- reports
def test_a_report_prints_its_tables_then_the_figures_as_the_last_line(capsys):
    report = Report([("first", [{"a": 1, "b": 0.5}]), ("second", [{"c": "x"}])], {"t_s": 0.1234567891, "n": 2})
    assert print_report(report) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines == ["first", "a  b  ", "-  ---", "1  0.5", "", "second", "c", "-", "x",
                     '{"t_s": 0.123457, "n": 2}']


def test_a_report_without_figures_prints_its_message_and_exit_code(capsys):
    assert print_report(Report(message="only 1 reachable views of 'car' for ur5: nothing to measure", exit_code=1)) == 1
    assert capsys.readouterr().out == "only 1 reachable views of 'car' for ur5: nothing to measure\n"


# ----------------------------------------------------------------------------- arm-nbv run
def _run_args(*argv: str) -> argparse.Namespace:
    return cli.build_parser(["run"]).parse_args(["run", *argv])


def test_run_flags_are_the_mission_config_fields_with_their_docstrings(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for flag, words in (("--motion-frames", "Extra mission.gif frames per step"), ("--no-gif", "Write mission.gif"),
                        ("--position-tolerance", "(default: 0.005)"), ("--robot", "Presets: panda"),
                        ("--config FILE.yaml", "YAML file of MissionConfig fields"),
                        ("--noise-std", "2/255, the paper's simulator")):
        assert flag in text and words in text, flag


def test_run_takes_its_settings_from_the_flags_over_the_file_over_the_defaults(tmp_path):
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump({"object": "teddy", "seed": 5, "planner": "random", "gif": False,
                                    "motion_frames": 2}))
    cfg = run_command_module.config_from_args(_run_args("--config", str(path), "--seed", "7", "--budget", "3"))
    assert (cfg.object, cfg.seed, cfg.gif, cfg.motion_frames, cfg.robot) == ("teddy", 7, False, 2, "ur5")
    assert (cfg.planner.name, cfg.planner.budget) == ("random", 3)
    default = run_command_module.config_from_args(_run_args("--no-summary"))
    assert (default.planner.name, default.seed, default.summary, default.gif) == ("uncertainty-probes", 0, False, True)
    named = run_command_module.config_from_args(_run_args("--config", str(path), "--planner", "uncertainty"))
    assert named.planner.name == "uncertainty" and named.object == "teddy"


def test_run_reads_a_planner_mapping_from_the_file(tmp_path):
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump({"planner": {"strategy": "random", "budget": 6, "candidates": 9}}))
    cfg = run_command_module.config_from_args(_run_args("--config", str(path), "--candidates", "4"))
    assert (cfg.planner.strategy, cfg.planner.budget, cfg.planner.candidates) == ("random", 6, 4)


@pytest.mark.parametrize("content, key", [({"seeds": 3}, "seeds"), ({"seed": "x"}, "seed"),
                                          ({"planner": {"strategy": "random", "budgett": 3}}, "planner.budgett")])
def test_a_wrong_key_of_the_run_file_names_the_file_and_the_key(tmp_path, content, key):
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(content))
    with pytest.raises(ConfigError) as err:
        run_command_module.config_from_args(_run_args("--config", str(path)))
    assert err.value.source == str(path) and err.value.key == key


def test_run_refuses_a_config_file_on_resume_and_writes_nothing(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("mission: {robot: ur5, object: car}\n")
    (tmp_path / "mission.yaml").write_text("seed: 3\n")
    assert cli.main(["run", "--resume", str(run), "--config", str(tmp_path / "mission.yaml"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("arm-nbv: error: --config: a resumed run keeps the configuration in") and "drop --config" in err
    assert sorted(p.name for p in run.iterdir()) == ["config.yaml"]


def test_resume_refuses_a_changed_field_by_its_flag_and_takes_the_output_flags(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text(yaml.safe_dump({"mission": {"robot": "ur5", "object": "car", "gif": False,
                                                                 "planner": {"strategy": "random", "budget": 4}}}))
    with pytest.raises(InputError, match="--motion-frames: 3 conflicts with the run's config.yaml"):
        run_command_module.resumed_config(run, _run_args("--resume", str(run), "--motion-frames", "3"))
    cfg = run_command_module.resumed_config(run, _run_args("--resume", str(run), "--gif", "--no-summary",
                                                           "--budget", "6", "--object", "car"))
    assert (cfg.gif, cfg.summary, cfg.planner.budget, cfg.object) == (True, False, 6, "car")


def test_every_command_is_a_module_of_commands(tmp_path):
    import importlib

    from arm_nbv.commands.bench import BENCHES

    names = [f"arm_nbv.commands.{c}" for c in cli.COMMANDS] + [f"arm_nbv.commands.bench.{b}" for b in BENCHES]
    for name in names:
        module = importlib.import_module(name)
        assert callable(module.add_arguments) and callable(module.main), name
    parser = cli.build_parser()  # every command's arguments at once: no flag is defined twice
    assert parser.parse_args(["bench", "render", "--backends"]).backends == "installed"
    assert parser.parse_args(["fit", str(tmp_path), "--depth"]).depth is True
    args = parser.parse_args(["eval", "planners", "--resolution", "16", "16"])
    assert args._module == "arm_nbv.commands.eval" and args.resolution == [16, 16]
