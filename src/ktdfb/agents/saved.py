"""Reading a saved agent (``.npz``) as untrusted data (private helper of :mod:`ktdfb.agents`).

A saved agent is a zip of ``.npy`` members: ``meta`` (a JSON string) and the agent's
arrays.  A file that someone hands over may lie about all of it, so nothing is allocated
from what it says before it is checked: the members' names, each member's declared size
(before anything is decompressed, so a zip bomb is refused unread), each array's dtype and
shape read from its ``.npy`` header against what the agent's features imply, and then the
values (finite, indices in range).  Every refusal is one :class:`ValueError` line naming
the file and what is wrong.
"""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np

__all__ = ["MAX_SAVED_BYTES", "MAX_META_BYTES", "read_arrays", "read_meta", "read_saved"]

MAX_SAVED_BYTES = 4 * 2**30
"""the largest agent file read (its arrays uncompressed): 4 GiB.  The largest built-in
agent, the octopus' unknown-accuracy agent with its 36 grid points, is 2.03 GB."""
MAX_META_BYTES = 2**20
"""the largest ``meta`` member (a JSON string of a few hundred bytes)"""
_HEADER = 64 * 1024   # an .npy header is at most a few hundred bytes


class _Refused(ValueError):
    pass


def _member_arrays(zf: zipfile.ZipFile, where: str) -> dict:
    """{name: (ZipInfo, shape, dtype)} of every ``.npy`` member, from the headers only."""
    out = {}
    total = 0
    for info in zf.infolist():
        if not info.filename.endswith(".npy") or "/" in info.filename:
            raise _Refused(f"{where} holds a member {info.filename!r} that is not an array of a saved agent")
        name = info.filename[:-4]
        total += info.file_size
        limit = MAX_META_BYTES if name == "meta" else MAX_SAVED_BYTES
        if info.file_size > limit or total > MAX_SAVED_BYTES + MAX_META_BYTES:
            raise _Refused(f"{where}: member {name!r} would take {info.file_size} bytes (at most "
                           f"{limit} are read)")
        with zf.open(info) as fp:
            try:
                version = np.lib.format.read_magic(fp)
                reader = {(1, 0): np.lib.format.read_array_header_1_0,
                          (2, 0): np.lib.format.read_array_header_2_0}.get(version)
                if reader is None:
                    raise ValueError(f"npy format {version}")
                shape, fortran, dtype = reader(fp, max_header_size=_HEADER)
            except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
                raise _Refused(f"{where}: member {name!r} is not an array ({e})") from None
        if fortran or dtype.hasobject:
            raise _Refused(f"{where}: member {name!r} is not a C-ordered array of numbers")
        need = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if need > info.file_size:
            raise _Refused(f"{where}: member {name!r} says shape {shape} but holds fewer bytes")
        out[name] = (info, tuple(shape), dtype)
    return out


def _read_member(zf, entry, where, name):
    info, _, _ = entry
    with zf.open(info) as fp:
        try:
            return np.lib.format.read_array(fp, allow_pickle=False, max_header_size=_HEADER)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as e:
            raise _Refused(f"{where}: member {name!r} cannot be read ({e})") from None


def _meta(zf, members, where) -> dict:
    if "meta" not in members:
        raise _Refused(f"{where} is not a saved agent (no meta member)")
    _, shape, dtype = members["meta"]
    if shape != () or dtype.kind != "U":
        raise _Refused(f"{where}: meta is not a JSON string")
    text = str(_read_member(zf, members["meta"], where, "meta"))
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError):
        raise _Refused(f"{where}: meta is not JSON") from None
    if not isinstance(meta, dict):
        raise _Refused(f"{where}: meta is not a JSON object")
    for key, kind in (("agent", str), ("config", dict), ("n_actions", int), ("dim", int), ("t", int)):
        v = meta.get(key)
        if not isinstance(v, kind) or isinstance(v, bool):
            raise _Refused(f"{where}: meta {key} must be a {kind.__name__}, got {v!r}"[:200])
    extra = set(meta) - {"agent", "config", "n_actions", "dim", "t", "domain", "means_only"}
    if extra:
        raise _Refused(f"{where}: meta has unknown fields {sorted(extra)}"[:200])
    if "domain" in meta and not isinstance(meta["domain"], str):
        raise _Refused(f"{where}: meta domain must be a string")
    if "means_only" in meta and meta["means_only"] is not True:
        raise _Refused(f"{where}: meta means_only must be true where present")
    if meta["t"] < 0:
        raise _Refused(f"{where}: meta t must be >= 0, got {meta['t']}")
    return meta


def _open(source):
    """(zip file, the name to show) of a path, bytes or binary file; ValueError if not a zip."""
    if isinstance(source, (bytes, bytearray)):
        source, where = io.BytesIO(source), "the saved agent"
    elif hasattr(source, "read"):
        where = str(getattr(source, "name", "the saved agent"))
        source.seek(0)
    else:
        where = str(source)
    try:
        return zipfile.ZipFile(source), where
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise ValueError(f"{where} is not a saved agent (not an .npz: {e})") from None


def read_meta(source) -> dict:
    """The checked ``meta`` of a saved agent (agent name, settings, n_actions, dim, t and
    the domain it learned on, if it says): what picks the features before arrays are read."""
    zf, where = _open(source)
    with zf:
        try:
            return _meta(zf, _member_arrays(zf, where), where)
        except _Refused as e:
            raise ValueError(str(e)) from None
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise ValueError(f"{where} is not a readable saved agent ({e})") from None


def read_saved(source, *, n_actions: int, dim: int, shapes, only=None) -> tuple[dict, dict]:
    """(meta, arrays) of the saved agent ``source`` (a path, bytes or a binary file),
    checked against the features' ``n_actions`` and ``dim`` before any array is read.
    ``shapes(meta, headers)``: the agent class's expected members, ``{name: (shape,
    dtype kind, required)}``, given the meta and ``{name: shape}`` of the file's headers
    (an agent whose array lengths vary, such as a pruned grid, reads its lengths from
    there and bounds them).  ``only``: read these arrays alone (the others are checked
    from their headers but not read).  ValueError, one line, for anything else."""
    zf, where = _open(source)
    with zf:
        try:
            members = _member_arrays(zf, where)
            meta = _meta(zf, members, where)
            if (meta["n_actions"], meta["dim"]) != (n_actions, dim):
                raise _Refused(f"{where} holds an agent of {meta['n_actions']} actions and dimension "
                               f"{meta['dim']}; its domain's features have {n_actions} and {dim}")
            want = shapes(meta, {k: v[1] for k, v in members.items()})
            for name in set(members) - {"meta"}:
                if name not in want:
                    raise _Refused(f"{where} holds an array {name!r} that a {meta['agent']} agent does not save")
            arrays = {}
            for name, (shape, kind, required) in want.items():
                if name not in members:
                    if required:
                        raise _Refused(f"{where} lacks the array {name!r}")
                    continue
                _, got, dtype = members[name]
                if got != shape or dtype.kind != kind:
                    raise _Refused(f"{where}: array {name!r} has shape {got} and dtype {dtype}, "
                                   f"expected {shape} of kind {kind!r}")
                if only is None or name in only:
                    arrays[name] = _read_member(zf, members[name], where, name)
        except _Refused as e:
            raise ValueError(str(e)) from None
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise ValueError(f"{where} is not a readable saved agent ({e})") from None
    for name, a in arrays.items():
        if a.dtype.kind == "f" and name != "log_weights" and not np.isfinite(a).all():
            raise ValueError(f"{where}: array {name!r} holds values that are not finite")
    return meta, arrays


def read_arrays(source, what: str) -> dict:
    """Every array of an ``.npz`` of plain numeric arrays (a logged final posterior), read
    with the checks of :func:`read_saved` but no expected shapes: sizes declared within
    :data:`MAX_SAVED_BYTES` in all, numbers only.  ValueError naming ``what``."""
    if isinstance(source, (bytes, bytearray)):
        source = io.BytesIO(source)
    try:
        zf = zipfile.ZipFile(source)
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise ValueError(f"{what} is not an .npz ({e})") from None
    with zf:
        try:
            members = _member_arrays(zf, what)
            out = {}
            for name, entry in members.items():
                if entry[2].kind not in "fiub":
                    raise _Refused(f"{what}: member {name!r} is not an array of numbers")
                out[name] = _read_member(zf, entry, what, name)
            return out
        except _Refused as e:
            raise ValueError(str(e)) from None
        except (zipfile.BadZipFile, OSError, EOFError) as e:
            raise ValueError(f"{what} cannot be read ({e})") from None
