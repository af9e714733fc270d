"""Output files that never destroy an input (private helper of the command line).

Two rules.  A command refuses an output path that is one of its inputs: the same path,
the same file through a soft or a hard link, or a file beside an input that SQLite keeps
with it (``-wal``, ``-shm``, ``-journal``).  And a file is written under a fresh name in
its own folder (``.NAME.XXXXXXXX.part``, made by :func:`tempfile.mkstemp`, so never a
name that exists) and renamed over the output only when whole.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile

__all__ = ["REPORT_FILES", "overlap", "written_whole"]

REPORT_FILES = ("table2.md", "table2.csv", "figure2.png", "figure2.csv", "figure3.png", "figure3.csv",
                "deviations.md", "deviations.csv", "fewer_labels.md", "fewer_labels.csv", "fewer_labels.png",
                "paper_scale.md")
"""the files ``report`` and ``reproduce`` may write into their ``--out`` folder"""

_SIDECARS = ("", "-wal", "-shm", "-journal")


def _same(a: pathlib.Path, b: pathlib.Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def overlap(outputs: dict, inputs: dict) -> str | None:
    """The first clash of an output with an input, in words (None: none): ``outputs`` and
    ``inputs`` map an argument's name (``--gif``) to its path, or to a list of paths."""
    def flat(d):
        for name, paths in d.items():
            for p in paths if isinstance(paths, (list, tuple)) else [paths]:
                if p is not None:
                    yield name, pathlib.Path(p)

    ins = list(flat(inputs))
    for oname, out in flat(outputs):
        for iname, inp in ins:
            for side in _SIDECARS:
                if _same(out, inp.with_name(inp.name + side)):
                    what = f"{iname} {inp}" + (f"'s {side} file" if side else "")
                    return f"{oname} {out} is {what}: writing it would destroy an input"
    return None


@contextlib.contextmanager
def written_whole(out):
    """A fresh temporary path beside ``out`` to write to; renamed to ``out`` when the
    block ends without error, removed otherwise."""
    out = pathlib.Path(out)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent if str(out.parent) else ".")
    os.close(fd)
    tmp = pathlib.Path(tmp)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)     # the mode a plain open() would give, not mkstemp's 0600
    try:
        yield tmp
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
