"""``arm-nbv bench NAME``: one command module per benchmark of :mod:`arm_nbv.bench`.

Each benchmark's settings are the ``Settings`` dataclass of its module, one flag per field
(:class:`~arm_nbv.commands._flags.DataclassFlags`); the benchmark returns a
:class:`~arm_nbv.bench._report.Report`, which the command prints: its tables, then the
figures as the last line (one JSON object).
"""

import argparse
import importlib

BENCHES = {
    "reach": "IK + collision reachability filter vs PyBullet IK",
    "motion": "OMPL planning + simplification + Ruckig timing vs TOPPRA",
    "sim": "wrist-camera capture and trajectory execution speed",
    "render": "scoring 50 candidates with the uncertainty renderer",
    "mission": "a whole 20-view UR5 car mission",
    "train": "training throughput: one process against data-parallel ones",
}
"""bench NAME -> one-line help; the command is ``arm_nbv.commands.bench.NAME``."""


def settings_command(name: str):
    """``(add_arguments, main)`` of ``bench NAME`` whose every flag is a field of
    ``arm_nbv.bench.NAME.Settings`` and whose result is that module's ``run(settings)``."""
    from .._common import print_report  # the flags' machinery loads only for the bench that runs,
    from .._flags import DataclassFlags  # not for every `arm-nbv` (cli imports BENCHES from here)

    bench = importlib.import_module(f"arm_nbv.bench.{name}")
    flags = DataclassFlags(bench.Settings, config_flag=None)

    def add_arguments(parser: argparse.ArgumentParser) -> None:
        flags.add_to(parser)

    def main(args: argparse.Namespace) -> int:
        return print_report(bench.run(flags.build(args)))

    return add_arguments, main
