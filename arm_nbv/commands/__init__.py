"""The ``arm-nbv`` sub-commands: each module parses its arguments and prints its results.

A command module provides ``add_arguments(parser)`` and ``main(args) -> int`` and calls the
library, which neither parses arguments nor prints: ``run``, ``view``, ``fit``, ``data``,
``train``, ``eval``, ``demo``, and ``bench NAME`` (:mod:`arm_nbv.commands.bench`). A
command's settings are a config dataclass where it has one, its flags made from the fields
(:mod:`arm_nbv.commands._flags`); every command ends an error the same way
(:func:`arm_nbv.commands._common.run_command`).
"""
