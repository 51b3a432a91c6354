"""Evaluation metrics, aggregation statistics and figures for MTC experiments.

``interquartile_mean`` and ``performance_profiles`` need ``rliable`` and the plotting
functions need ``matplotlib`` (both in the ``recipes`` extra); they are imported when
called, so the rest of this package works without them.
"""

from torchrl_mtc.metrics import compressibility, plots, predictability, statistics
from torchrl_mtc.metrics.compressibility import *  # noqa: F403
from torchrl_mtc.metrics.plots import *  # noqa: F403
from torchrl_mtc.metrics.predictability import *  # noqa: F403
from torchrl_mtc.metrics.statistics import *  # noqa: F403

# Each module's ``__all__`` is the one list of its public names.
__all__: list[str] = []
__all__ += compressibility.__all__
__all__ += plots.__all__
__all__ += predictability.__all__
__all__ += statistics.__all__
