"""``arm-nbv bench mission``: :mod:`arm_nbv.bench.mission`, every flag a field of its ``Settings``."""

from . import settings_command

add_arguments, main = settings_command("mission")
