"""``arm-nbv bench NAME``: one command module per benchmark of :mod:`arm_nbv.bench`.

Each benchmark's settings are the ``Settings`` dataclass of its module, one flag per field
(:class:`~arm_nbv.commands._flags.DataclassFlags`); the benchmark returns a
:class:`~arm_nbv.bench._report.Report`, which the command prints: its tables, then the
figures as the last line (one JSON object).
"""

BENCHES = {
    "reach": "IK + collision reachability filter vs PyBullet IK",
    "motion": "OMPL planning + simplification + Ruckig timing vs TOPPRA",
    "sim": "wrist-camera capture and trajectory execution speed",
    "render": "scoring 50 candidates with the uncertainty renderer",
    "mission": "a whole 20-view UR5 car mission",
    "train": "training throughput: one process against data-parallel ones",
}
"""bench NAME -> one-line help; the command is ``arm_nbv.commands.bench.NAME``."""
