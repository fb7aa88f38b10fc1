"""Training the uncertainty renderer on rendered multi-view data.

- :mod:`~arm_nbv.train.config`: :class:`TrainConfig`, the settings of one run;
- :mod:`~arm_nbv.train.data`: :class:`TrainingData`, the object folders of ``arm-nbv data``
  in memory;
- :mod:`~arm_nbv.train.trainer`: :class:`Trainer`, one optimisation step (the batch, the
  loss), and :func:`train`, a whole run (its folder, checkpoints, resume);
- :mod:`~arm_nbv.train.parallel`: the step shared by data-parallel CPU processes.

``arm-nbv train`` (:mod:`arm_nbv.commands.train`) is its command line.
"""

from .config import TrainConfig
from .data import TrainingData
from .trainer import Trainer, train

__all__ = ["TrainConfig", "TrainingData", "Trainer", "train"]
