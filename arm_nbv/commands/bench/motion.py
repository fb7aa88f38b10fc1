"""``arm-nbv bench motion``: :mod:`arm_nbv.bench.motion`, every flag a field of its ``Settings``."""

from . import settings_command

add_arguments, main = settings_command("motion")
