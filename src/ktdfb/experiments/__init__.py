"""The experiments layer: many runs, and what is made of their records.

Run (:mod:`~ktdfb.experiments.runner`, :mod:`~ktdfb.experiments.backends`), record
(:mod:`~ktdfb.experiments.store`), analyse (:mod:`~ktdfb.experiments.analysis`,
:mod:`~ktdfb.experiments.cells`, :mod:`~ktdfb.experiments.verdicts`) and present
(:mod:`~ktdfb.experiments.tables`, :mod:`~ktdfb.experiments.plots`,
:mod:`~ktdfb.experiments.results`) as separate modules, one job each (docs/layout.md).
"""

from .runner import TrialConfig, run_trial
from .store import Store

__all__ = ["TrialConfig", "run_trial", "Store"]
