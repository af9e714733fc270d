"""numba's cache of the compiled kernels: whether it holds them (so a first run can say
that it is compiling, which takes a minute once and is then loaded from the cache), and
compiling them in one process at a time, so that the workers of a sweep on one machine
compile each kernel once between them."""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile

__all__: list[str] = []

# the first run of each built-in domain and agent on an empty cache, in seconds, on a
# 2-core machine (benchmarks/compile.py, docs/performance.md "First run"): most of it is
# numba compiling the feedback kernel and the truncated-normal engine it calls
FIRST_RUN_S = {
    "pendulum": {"ktd": 2, "ktd-fb": 29, "ktd-fb-unknown": 51, "bql-ps": 10},
    "mountain-car": {"ktd": 2, "ktd-fb": 32, "ktd-fb-unknown": 46, "bql-ps": 11},
    "acrobot": {"ktd": 2, "ktd-fb": 34, "ktd-fb-unknown": 45, "bql-ps": 12},
    "octopus": {"ktd": 8, "ktd-fb": 61, "ktd-fb-unknown": 113, "bql-ps": 46},
}

# the modules that define cached kernels (numba writes MODULE.FUNCTION-LINE.pyXY.nbi
# beside them, in __pycache__)
_KERNEL_MODULES = ("maths/_special", "maths/linalg", "maths/feedback_kernels", "maths/_small_linalg",
                   "maths/tmvn/_quad", "maths/tmvn/_exact", "maths/tmvn/_sobol", "maths/tmvn/_qmc",
                   "maths/tmvn/items", "domains/envs/_octopus_model")
_PACKAGE = pathlib.Path(__file__).resolve().parent.parent   # the ktdfb folder


def kernels_cached() -> bool:
    """True when every kernel module has cached kernels (or numba caches elsewhere:
    NUMBA_CACHE_DIR, where this check does not look)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return True
    for mod in _KERNEL_MODULES:
        folder, _, name = ("/" + mod).rpartition("/")
        cache = _PACKAGE / folder.lstrip("/") / "__pycache__"
        if not any(cache.glob(f"{name}.*.nbi")):
            return False
    return True


def first_run_estimate(pairs) -> int:
    """Seconds the kernels of a first run of ``pairs`` ((domain, agent) each) take to
    compile, about: the most measured (:data:`FIRST_RUN_S`) over the pairs; a domain
    not measured (a user's own) counts as the agent's slowest built-in one."""
    slowest = {a: max(row[a] for row in FIRST_RUN_S.values()) for a in next(iter(FIRST_RUN_S.values()))}
    worst = max(slowest.values())
    return max((FIRST_RUN_S.get(d, slowest).get(a, worst) for d, a in pairs), default=0)


_WARM: set = set()


def _lock_path() -> pathlib.Path:
    """A lock file where the kernels are cached (NUMBA_CACHE_DIR, or the package's own
    __pycache__), or in the temporary folder where that cannot be written."""
    folder = pathlib.Path(os.environ.get("NUMBA_CACHE_DIR") or _PACKAGE / "__pycache__")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if os.access(folder, os.W_OK):
            return folder / ".ktdfb-compile.lock"
    except OSError:
        pass
    return pathlib.Path(tempfile.gettempdir()) / f".ktdfb-compile-{os.getuid()}.lock"


@contextlib.contextmanager
def _exclusive(path: pathlib.Path):
    """Hold an exclusive advisory lock on ``path`` (POSIX ``flock``; no lock where there is none)."""
    try:
        import fcntl
    except ImportError:          # not POSIX: no lock, each process compiles what it needs
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def compile_once(domain: str, agent: str, *, warm=None) -> None:
    """Have the kernels that trials of (``domain``, ``agent``) run compiled or loaded in
    this process, one process of the machine at a time: the first compiles them into the
    cache while the others wait, and then load them from it.  Once per process and pair.
    ``warm``: the work that compiles them (default: a few steps of a throwaway session of
    that domain and agent, a label on each; its results are discarded, and a trial's are
    the same whichever process compiled)."""
    if (domain, agent) in _WARM:
        return
    with _exclusive(_lock_path()):
        (warm or _warm_session)(domain, agent)
    _WARM.add((domain, agent))


def _warm_session(domain: str, agent: str, steps: int = 3) -> None:
    from .session import Session, SessionConfig

    sess = Session(SessionConfig(domain, agent))
    feedback = sess.agent.uses_feedback
    for i in range(steps):
        sess.step((lambda s, a, i=i: i % 2 == 0) if feedback else None)   # a good label, then a bad one
    sess.flush()
    sess.env.close()
