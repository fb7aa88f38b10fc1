"""``arm-nbv bench reach``: :mod:`arm_nbv.bench.reach`, every flag a field of its ``Settings``."""

from . import settings_command

add_arguments, main = settings_command("reach")
