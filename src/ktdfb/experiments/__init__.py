"""Run / record / analyse / plot as separate layers (bsuite's habit)."""

from .runner import TrialConfig, run_trial
from .store import Store

__all__ = ["TrialConfig", "run_trial", "Store"]
