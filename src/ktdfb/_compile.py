"""Whether numba's cache already holds the compiled kernels (so a first run can say that
it is compiling, which takes minutes once and is then loaded from the cache)."""

from __future__ import annotations

import os
import pathlib

__all__: list[str] = []

# the first run of each built-in domain and agent on an empty cache, in seconds, on a
# 2-core machine (benchmarks/compile.py, docs/performance.md "First run"): most of it is
# numba compiling the feedback kernel and the truncated-normal engine it calls
FIRST_RUN_S = {"ktd": 5, "ktd-fb": 51, "ktd-fb-unknown": 84, "bql-ps": 36}

# the modules that define cached kernels (numba writes MODULE.FUNCTION-LINE.pyXY.nbi
# beside them, in __pycache__)
_KERNEL_MODULES = ("_special", "_linalg", "_feedback_kernels", "tmvn/_small_linalg", "tmvn/_quad", "tmvn/_exact",
                   "tmvn/_sobol", "tmvn/_qmc", "tmvn/_items", "envs/_octopus_model")


def kernels_cached() -> bool:
    """True when every kernel module has cached kernels (or numba caches elsewhere:
    NUMBA_CACHE_DIR, where this check does not look)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return True
    root = pathlib.Path(__file__).resolve().parent
    for mod in _KERNEL_MODULES:
        folder, _, name = ("/" + mod).rpartition("/")
        cache = root / folder.lstrip("/") / "__pycache__"
        if not any(cache.glob(f"{name}.*.nbi")):
            return False
    return True


def first_run_estimate(agents) -> int:
    """Seconds the kernels of a first run of ``agents`` take to compile, about (the most
    measured over the built-in domains: :data:`FIRST_RUN_S`)."""
    return max((FIRST_RUN_S.get(a, max(FIRST_RUN_S.values())) for a in agents), default=0)
