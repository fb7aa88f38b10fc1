"""``arm-nbv bench sim``: :mod:`arm_nbv.bench.sim`, every flag a field of its ``Settings``."""

from . import settings_command

add_arguments, main = settings_command("sim")
