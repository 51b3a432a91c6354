"""The analysis of a sweep of training runs, for a notebook as for ``recipes/aggregate.py``.

Three layers, each usable alone:

- :mod:`~torchrl_mtc.analysis.runs` reads run folders (``config.yaml``, ``metrics.csv`` and the
  CSVs of ``recipes/evaluate.py``);
- :mod:`~torchrl_mtc.analysis.tables`, :mod:`~torchrl_mtc.analysis.comparison` and
  :mod:`~torchrl_mtc.analysis.dual` compute tables from them: rows of dicts, the CSVs' rows, and
  per-seed samples as arrays;
- :mod:`~torchrl_mtc.analysis.writers` writes the CSVs, markdown tables and figures, and
  :func:`aggregate` all of them.

It reads configs with ``omegaconf`` and draws with ``matplotlib`` (the ``recipes`` extra).

Examples:
    >>> from pathlib import Path
    >>> from torchrl_mtc import analysis
    >>> runs = analysis.find_runs(Path("docs/results/walker_stand/runs"))
    >>> tasks, scores, seeds = analysis.final_return_scores(runs)
    >>> tasks, seeds
    (['walker_stand'], {'sac': [0, 1, 2], 'mtc_fast_dual': [0, 1, 2], 'mtc_noa_fast_dual': [0, 1, 2]})
"""

from torchrl_mtc.analysis import comparison, dual, runs, tables, writers
from torchrl_mtc.analysis.comparison import *  # noqa: F403
from torchrl_mtc.analysis.dual import *  # noqa: F403
from torchrl_mtc.analysis.runs import *  # noqa: F403
from torchrl_mtc.analysis.tables import *  # noqa: F403
from torchrl_mtc.analysis.writers import *  # noqa: F403

# Each module's ``__all__`` is the one list of its public names.
__all__: list[str] = []
__all__ += comparison.__all__
__all__ += dual.__all__
__all__ += runs.__all__
__all__ += tables.__all__
__all__ += writers.__all__
