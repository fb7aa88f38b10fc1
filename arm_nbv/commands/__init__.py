"""The ``arm-nbv`` sub-commands: each module parses its arguments and prints its results.

A command module provides ``add_arguments(parser)`` and ``main(args) -> int`` and calls the
library, which neither parses arguments nor prints.
"""
