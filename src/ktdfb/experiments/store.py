"""An embedded SQLite store of finished trials and live sessions (WAL; one writer).

One row per finished trial, written in one transaction, keyed by the trial's
configuration: a sweep that is killed (SIGKILL included) and restarted finds exactly
the trials that finished, and never a half-written one.

Live sessions (:mod:`ktdfb.frontends.live`): one row per session (its configuration, and at the
end its step count and final posterior), one row per labelled step (step, state,
action, label, wall-clock times), written as each step closes.
"""

from __future__ import annotations

import csv
import glob
import io
import json
import math
import os
import pathlib
import sqlite3
import time

import numpy as np

from .records import check_record, final_arrays, int_list

__all__ = ["Store", "StoreError", "check_store_path", "read_csv_export", "read_records", "append_csv_export"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    key TEXT PRIMARY KEY,
    domain TEXT NOT NULL, agent TEXT NOT NULL, rho_tp REAL NOT NULL, rho_tn REAL NOT NULL,
    seed INTEGER NOT NULL, steps INTEGER NOT NULL,
    finished INTEGER NOT NULL, episode_ends TEXT NOT NULL, wall_s REAL NOT NULL,
    counts TEXT NOT NULL, version TEXT NOT NULL, restarts TEXT NOT NULL DEFAULT '[]',
    platform TEXT NOT NULL DEFAULT '',
    variant TEXT NOT NULL DEFAULT '', overflow INTEGER NOT NULL DEFAULT 0, cpu_s REAL DEFAULT NULL,
    label_budget REAL NOT NULL DEFAULT 1.0, query TEXT NOT NULL DEFAULT '', labels INTEGER DEFAULT NULL
)
"""
_SESSION_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS sessions (
        id TEXT PRIMARY KEY, config TEXT NOT NULL, created REAL NOT NULL,
        steps INTEGER, finished INTEGER, final BLOB, version TEXT NOT NULL, agent BLOB)""",
    """CREATE TABLE IF NOT EXISTS session_labels (
        session TEXT NOT NULL, step INTEGER NOT NULL, state TEXT NOT NULL, action INTEGER NOT NULL,
        label INTEGER NOT NULL, label_wall REAL NOT NULL, closed_wall REAL,
        PRIMARY KEY (session, step))""",
    """CREATE TABLE IF NOT EXISTS session_asked (
        session TEXT NOT NULL, step INTEGER NOT NULL, PRIMARY KEY (session, step))""",
    # a session's saved agent in parts (an octopus agent passes SQLite's 1 GB blob limit)
    """CREATE TABLE IF NOT EXISTS session_chunks (
        session TEXT NOT NULL, part INTEGER NOT NULL, data BLOB NOT NULL, PRIMARY KEY (session, part))""",
)
CHUNK = 128 * 2**20
"""bytes per part of a session's saved agent"""
_DIGEST = b"sha256:"
# explicit column order (a store migrated by ALTER TABLE has the later columns last as well)
_SELECT = ("key, domain, agent, rho_tp, rho_tn, seed, steps, finished, episode_ends, wall_s, counts, version, "
           "restarts, platform, variant, overflow, cpu_s, label_budget, query, labels")
_PLACEHOLDERS = ",".join("?" for _ in _SELECT.split(", "))
_COLUMNS = ("domain", "agent", "rho_tp", "rho_tn", "seed", "steps", "finished", "wall_s", "counts", "version")
# an export holds every field of a record, so read_csv_export gives back what the store held
_EXPORT_COLUMNS = _COLUMNS + ("episode_ends", "restarts", "key", "platform", "variant", "overflow", "cpu_s",
                               "label_budget", "query", "labels")
# absent from exports written before records said them (platform: 0.4.0; variant and
# overflow: 0.6.0; cpu_s: 0.8.2): read as '', '' (the default settings), 0 (no overflow)
# and None (not measured); label_budget, query and labels (labels given): 1 (every step
# asked), '' and None (not counted)
_OPTIONAL_COLUMNS = ("platform", "variant", "overflow", "cpu_s", "label_budget", "query", "labels")
# columns added to the trials table after its first release, with their definitions
_ADDED_COLUMNS = (("restarts", "TEXT NOT NULL DEFAULT '[]'"), ("platform", "TEXT NOT NULL DEFAULT ''"),
                  ("variant", "TEXT NOT NULL DEFAULT ''"), ("overflow", "INTEGER NOT NULL DEFAULT 0"),
                  ("cpu_s", "REAL DEFAULT NULL"), ("label_budget", "REAL NOT NULL DEFAULT 1.0"),
                  ("query", "TEXT NOT NULL DEFAULT ''"), ("labels", "INTEGER DEFAULT NULL"))


class StoreError(ValueError):
    """The store cannot be opened or written."""


class _NoTables(StoreError):
    """An SQLite database with no tables at all: not a store to read, but one a writer may
    make a store of."""


def check_store_path(path) -> pathlib.Path:
    """Raise StoreError unless ``path`` can hold a store; touches nothing on disk."""
    path = pathlib.Path(path)
    parent = path.parent if str(path.parent) else pathlib.Path(".")
    if path.exists() and not path.is_file():
        raise StoreError(f"store path {path} exists and is not a file")
    if not parent.is_dir():
        raise StoreError(f"store {path} is not writable (directory {parent} does not exist)")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise StoreError(f"store {path} is not writable")
    return path


def _file_state(path: pathlib.Path):
    """What changes when a writer touches a store: the main file's size and mtime, and
    whether a write-ahead log exists beside it (it does while any writer has it open)."""
    st = path.stat()
    return st.st_size, st.st_mtime_ns, path.with_name(path.name + "-wal").exists()


def _make_tables(conn: sqlite3.Connection) -> None:
    """Put the store's tables in the database ``conn`` opens (WAL mode), adding the columns
    a store written by an earlier version lacks.  A store that has them all is left alone
    (no write lock is taken); otherwise the change is made under the write lock, so two
    processes that open one store at once neither see it half-made nor add a column twice."""
    conn.execute("PRAGMA journal_mode=WAL")

    def columns(table):
        return {row[1] for row in conn.execute(f"PRAGMA table_info({table})")}

    if (set(_SELECT.split(", ")) <= columns("trials") and "agent" in columns("sessions")
            and columns("session_labels") and columns("session_asked") and columns("session_chunks")):
        return
    conn.execute("BEGIN IMMEDIATE")
    conn.execute(_SCHEMA)
    cols = columns("trials")
    for name, definition in _ADDED_COLUMNS:   # a store written before the column existed
        if name not in cols:
            conn.execute(f"ALTER TABLE trials ADD COLUMN {name} {definition}")
    for stmt in _SESSION_SCHEMA:
        conn.execute(stmt)
    if "agent" not in columns("sessions"):
        conn.execute("ALTER TABLE sessions ADD COLUMN agent BLOB")   # a store from before
    conn.commit()


def _create(path: pathlib.Path) -> None:
    """Make a new, empty store at ``path`` in one step: built whole under a temporary name
    beside it and hard-linked into place, so no process ever opens a store that is still
    being made.  If another process links its store first, that one is kept.  Where the
    file system has no hard links the store is made in place instead (by the caller)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.new")
    try:
        conn = sqlite3.connect(tmp)
        try:
            _make_tables(conn)
        finally:
            conn.close()
        try:
            os.link(tmp, path)
        except OSError:   # another process linked its store first, or no hard links here
            pass
    except sqlite3.DatabaseError as e:
        raise StoreError(f"store {path} cannot be created: {e}") from None
    finally:
        for leftover in (tmp, tmp.with_name(tmp.name + "-wal"), tmp.with_name(tmp.name + "-shm")):
            leftover.unlink(missing_ok=True)


def _remove_new_sidecars(sidecars, existed) -> None:
    """After a failed open (a full disk): the ``-wal`` and ``-shm`` that this open made and
    left empty or unused are removed, so that readers do not meet a stale log; files that
    existed before (another process's) are left alone."""
    wal, shm = sidecars
    if not existed[0] and wal.exists() and wal.stat().st_size == 0:
        wal.unlink(missing_ok=True)
    if not existed[1] and not wal.exists():
        shm.unlink(missing_ok=True)


STALE_TEMPORARY_S = 60.0
"""Age in seconds past which a temporary file of :func:`_create` is a dead process's."""


def _remove_stale_temporaries(path: pathlib.Path) -> None:
    """Delete the temporary files of :func:`_create` that a process killed while making a
    store at ``path`` left beside it: making one takes milliseconds, so a file older than
    :data:`STALE_TEMPORARY_S` has no owner left.  Files it cannot delete are left."""
    now = time.time()
    for f in path.parent.glob(glob.escape(f".{path.name}.") + "*.new*"):
        try:
            if now - f.stat().st_mtime > STALE_TEMPORARY_S:
                f.unlink()
        except OSError:
            pass


class Store:
    """Trials on disk at ``path`` (created if absent).

    ``readonly=True`` opens an existing store for reading only, as ``report``, ``export``
    and ``replay`` do: nothing on disk is created or changed (a read-only file system
    works), and a file that is not a store is refused without being touched.  A store that
    a writer has open (its ``-wal`` log exists) is read through SQLite's shared read-only
    mode; one that nobody has open is read as immutable (SQLite would otherwise leave a
    ``-wal`` and ``-shm`` beside it), and read again the shared way should a writer open
    it meanwhile.  ``timeout``: seconds a write waits for another writer's lock.
    """

    def __init__(self, path, *, readonly: bool = False, timeout: float = 30.0):
        self.readonly = readonly
        self._immutable = False
        self._timeout = timeout
        if readonly:
            self.path = pathlib.Path(path)
            self._open_readonly(timeout)
            return
        self.path = check_store_path(path)
        if self.path.exists() and self.path.stat().st_size > 0:
            # checked read-only first: a damaged file is refused before SQLite opens it for
            # writing (which would leave a -wal and -shm beside it)
            try:
                with Store(self.path, readonly=True, timeout=timeout) as existing:
                    existing.check_integrity()
            except _NoTables:
                pass          # an empty database, made a store below
        elif not self.path.exists():
            _create(self.path)
        sidecars = [self.path.with_name(self.path.name + s) for s in ("-wal", "-shm")]
        existed = [f.exists() for f in sidecars]
        try:
            # one writer at a time, but not always on the creating thread (the live
            # server writes from its event loop's thread)
            self.conn = sqlite3.connect(self.path, timeout=timeout, check_same_thread=False)
            _make_tables(self.conn)
        except sqlite3.DatabaseError as e:
            if getattr(self, "conn", None) is not None:
                self.conn.close()
            _remove_new_sidecars(sidecars, existed)
            raise StoreError(f"store {self.path} cannot be used: {e}") from None
        self._select = _SELECT
        _remove_stale_temporaries(self.path)

    def _open_readonly(self, timeout: float, *, shared: bool | None = None) -> None:
        path = self.path
        if not path.is_file():
            raise StoreError(f"store {path}: no such file")
        try:
            self._state = _file_state(path)
            self._immutable = not self._state[2] if shared is None else not shared
            uri = path.resolve().as_uri() + ("?mode=ro&immutable=1" if self._immutable else "?mode=ro")
            self.conn = sqlite3.connect(uri, uri=True, timeout=timeout, check_same_thread=False)
            tables = {t for (t,) in self.conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "trials" not in tables:
                self.conn.close()
                raise (StoreError if tables else _NoTables)(f"{path} is not a ktdfb store (it has no trials table)")
            cols = {row[1] for row in self.conn.execute("PRAGMA table_info(trials)")}
        except (sqlite3.DatabaseError, OSError) as e:
            raise StoreError(f"store {path} cannot be read: {e}") from None
        self._has_sessions = "sessions" in tables
        self._has_asked = "session_asked" in tables
        self._has_chunks = "session_chunks" in tables
        self._session_agent = self._has_sessions and "agent" in {
            row[1] for row in self.conn.execute("PRAGMA table_info(sessions)")}
        # a store written before a column was added: the column's default in its place
        defaults = {name: definition.rsplit("DEFAULT ", 1)[1] for name, definition in _ADDED_COLUMNS}
        self._select = ", ".join(c if c in cols or c not in defaults else defaults[c] for c in _SELECT.split(", "))

    def _query(self, sql: str, params=()) -> list:
        """Rows of a read; a read-only store read as immutable is read again through the
        shared mode if a writer touched it meanwhile (its snapshot may be stale)."""
        try:
            rows = self.conn.execute(sql, params).fetchall()
            if self._immutable and _file_state(self.path) != self._state:
                self.conn.close()
                self._open_readonly(self._timeout, shared=True)
                rows = self.conn.execute(sql, params).fetchall()
        except sqlite3.DatabaseError as e:
            raise StoreError(f"store {self.path} cannot be read: {e}") from None
        return rows

    def check_integrity(self) -> None:
        """StoreError unless SQLite's quick check finds every page of the store sound
        (it reads them all: milliseconds for a store of thousands of trials)."""
        rows = self._query("PRAGMA quick_check")
        if rows != [("ok",)]:
            raise StoreError(f"store {self.path} is damaged: {'; '.join(str(r[0]) for r in rows[:3])}")

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def keys(self) -> set[str]:
        return {k for (k,) in self._query("SELECT key FROM trials")}

    def put(self, record: dict) -> None:
        """Write one finished trial atomically (one transaction)."""
        c = record["config"]
        with self.conn:
            self.conn.execute(
                f"INSERT OR REPLACE INTO trials ({_SELECT}) VALUES ({_PLACEHOLDERS})",
                (record["key"], c["domain"], c["agent"], c["rho_tp"], c["rho_tn"], c["seed"], c["steps"],
                 record["finished"], json.dumps(record["episode_ends"]), record["wall_s"], record["counts"],
                 record["version"], json.dumps(record.get("restarts", [])), record.get("platform", ""),
                 c.get("variant", ""), record.get("overflow", 0), record.get("cpu_s"), c.get("label_budget", 1.0),
                 c.get("query", ""), record.get("labels")))

    def get(self, key: str) -> dict | None:
        rows = self._query(f"SELECT {self._select} FROM trials WHERE key = ?", (key,))
        return self._record(rows[0]) if rows else None

    def records(self) -> list[dict]:
        return [self._record(r) for r in self._query(f"SELECT {self._select} FROM trials ORDER BY key")]

    def _record(self, row) -> dict:
        """A trials row as a record, every field checked as a CSV row's is (a store is data:
        it may have been edited or damaged inside its pages); StoreError naming the store."""
        try:
            return _record_of_row(row)
        except (TypeError, ValueError, RecursionError) as e:
            key = row[0] if isinstance(row[0], str) else repr(row[0])
            raise StoreError(f"store {self.path}: the trial {key[:120]} is not a record ({e})"[:400]) from None

    # ------------------------------------------------------------ sessions
    def put_session(self, session_id: str, config: dict, version: str) -> None:
        """Register a new live session (its id must be new)."""
        with self.conn:
            try:
                self.conn.execute("INSERT INTO sessions (id, config, created, steps, finished, final, version) "
                                  "VALUES (?,?,?,?,?,?,?)",
                                  (session_id, json.dumps(config, sort_keys=True), time.time(), None, None, None,
                                   version))
            except sqlite3.IntegrityError:
                raise StoreError(f"session {session_id!r} already exists in {self.path}") from None

    def add_labels(self, session_id: str, records) -> None:
        """Write labelled steps (``ktdfb.runs.session.StepRecord``) of a session in one transaction."""
        rows = [(session_id, r.step, json.dumps([float(x) for x in r.state]), r.action, int(r.label), r.label_wall,
                 r.closed_wall) for r in records if r.label is not None]
        if rows:
            with self.conn:
                self.conn.executemany("INSERT INTO session_labels VALUES (?,?,?,?,?,?,?)", rows)

    def add_asked(self, session_id: str, steps) -> None:
        """Record the steps of a session that its agent asked about (a label budget below 1)."""
        rows = [(session_id, int(t)) for t in steps]
        if rows:
            with self.conn:
                self.conn.executemany("INSERT INTO session_asked VALUES (?,?)", rows)

    def finish_session(self, session_id: str, steps: int, finished: int, final, agent: bytes | None = None) -> None:
        """Record the session's length, its final posterior and the trained agent
        (``agent.save`` bytes, for ``ktdfb watch`` / ``evaluate``) in one transaction.
        ``final``: the posterior's digest (``agent.save``'s return: the agent is then the one
        copy of the posterior, stored in parts of :data:`CHUNK` bytes), or, as stores before
        0.10 did, a dict of its arrays (stored as .npz bytes)."""
        if isinstance(final, str):
            blob = _DIGEST + final.encode()
        else:
            buf = io.BytesIO()
            np.savez(buf, **final)
            blob = buf.getvalue()
        view = memoryview(agent) if agent is not None else None
        with self.conn:
            self.conn.execute("DELETE FROM session_chunks WHERE session = ?", (session_id,))
            if view is not None:
                self.conn.executemany("INSERT INTO session_chunks VALUES (?,?,?)",
                                      ((session_id, i, view[o:o + CHUNK])
                                       for i, o in enumerate(range(0, len(view), CHUNK))))
            self.conn.execute("UPDATE sessions SET steps = ?, finished = ?, final = ?, agent = ? WHERE id = ?",
                              (steps, finished, blob, None, session_id))

    def session(self, session_id: str) -> dict:
        """{'id', 'config', 'created', 'steps', 'finished', 'final' (arrays or None), 'labels'
        ({step: bool}), 'label_rows' (dicts), 'agent' (``agent.save`` bytes or None)};
        StoreError if absent."""
        if self.readonly and not self._has_sessions:
            raise StoreError(f"no session {session_id!r} in {self.path} (it holds no live sessions)")
        agent_col = "agent" if not self.readonly or self._session_agent else "NULL"
        rows = self._query("SELECT id, config, created, steps, finished, final, version, "
                           f"{agent_col} FROM sessions WHERE id = ?", (session_id,))
        row = rows[0] if rows else None
        if row is None:
            known = ", ".join(self.session_ids()) or "none"
            raise StoreError(f"no session {session_id!r} in {self.path} (sessions: {known})")
        sid, config, created, steps, finished, final, version, agent = row
        try:
            return self._session_record(sid, config, created, steps, finished, final, version, agent)
        except (TypeError, ValueError, RecursionError) as e:
            raise StoreError(f"store {self.path}: session {session_id!r} is not a logged session ({e})"[:400]) \
                from None

    def _session_record(self, sid, config, created, steps, finished, final, version, agent) -> dict:
        """A sessions row and its labels, every field checked (ValueError naming it)."""
        config = json.loads(_typed(config, str, "config"))
        if not isinstance(config, dict):
            raise ValueError("config must be a JSON object")
        for name, v in (("steps", steps), ("finished", finished)):
            if v is not None and (_typed(v, int, name) < 0):
                raise ValueError(f"{name} must be >= 0, got {v}")
        for name, v in (("final", final), ("agent", agent)):
            if v is not None and not isinstance(v, bytes):
                raise ValueError(f"{name} must be a blob")
        digest = None
        if final is not None and final.startswith(_DIGEST):
            digest, arrays = final[len(_DIGEST):].decode("ascii", "replace"), None
            if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
                raise ValueError("final must be a SHA-256 digest")
        else:
            arrays = None if final is None else final_arrays(final)
        if agent is None and (not self.readonly or self._has_chunks):
            parts = self._query("SELECT data FROM session_chunks WHERE session = ? ORDER BY part", (sid,))
            if parts and any(not isinstance(d, bytes) for (d,) in parts):
                raise ValueError("the saved agent's parts must be blobs")
            agent = b"".join(d for (d,) in parts) if parts else None
        rows = []
        for s, st, a, lab, lw, cw in self._query(
                "SELECT step, state, action, label, label_wall, closed_wall FROM session_labels "
                "WHERE session = ? ORDER BY step", (sid,)):
            state = json.loads(_typed(st, str, "a label's state"))
            if not (isinstance(state, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                    and math.isfinite(x) for x in state)):
                raise ValueError(f"the state of step {s!r} must be a list of finite numbers"[:160])
            step = _typed(s, int, "a label's step")
            if step < 1 or (steps is not None and step > steps) or _typed(a, int, "a label's action") < 0 \
                    or lab not in (0, 1):
                raise ValueError(f"the label of step {step} is not a step, action and 0 / 1 of this session")
            rows.append({"step": step, "state": state, "action": a, "label": bool(lab),
                         "label_wall": _typed(lw, float, "label_wall"),
                         "closed_wall": None if cw is None else _typed(cw, float, "closed_wall")})
        asked = []
        if not self.readonly or self._has_asked:
            asked = [_typed(t, int, "an asked step") for (t,) in self._query(
                "SELECT step FROM session_asked WHERE session = ? ORDER BY step", (sid,))]
        return {"id": sid, "config": config, "created": _typed(created, float, "created"), "steps": steps,
                "finished": finished, "final": arrays, "final_digest": digest,
                "labels": {r["step"]: r["label"] for r in rows},
                "label_rows": rows, "version": _typed(version, str, "version"), "agent": agent, "asked": asked}

    def session_ids(self) -> list[str]:
        if self.readonly and not self._has_sessions:
            return []
        return [s for (s,) in self._query("SELECT id FROM sessions ORDER BY created")]

    def export_csv(self, path) -> int:
        """One row per trial, every field of it (episode ends and forced restarts as JSON
        lists, then the key and the platform), so that :func:`read_csv_export` gives the records back
        exactly; returns the row count.  A few kilobytes per hundred trials: small enough
        to keep beside the results, where a store might be lost."""
        rows = self.records()
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(_EXPORT_COLUMNS)
            w.writerows(_csv_row(r) for r in rows)
        return len(rows)

    def export_parquet(self, path) -> int:
        """The same table as Parquet (needs pyarrow: pip install pyarrow)."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ImportError("Parquet export needs pyarrow: pip install pyarrow") from None
        rows = self.records()
        cols = {k: [r["config"][k] if k in r["config"] else r[k] for r in rows] for k in _COLUMNS}
        cols["episode_ends"] = [r["episode_ends"] for r in rows]
        cols["restarts"] = [r.get("restarts", []) for r in rows]
        cols["key"] = [r["key"] for r in rows]
        cols["platform"] = [r.get("platform", "") for r in rows]
        cols["variant"] = [r["config"].get("variant", "") for r in rows]
        cols["overflow"] = [r.get("overflow", 0) for r in rows]
        cols["cpu_s"] = [r.get("cpu_s") for r in rows]
        cols["label_budget"] = [r["config"].get("label_budget", 1.0) for r in rows]
        cols["query"] = [r["config"].get("query", "") for r in rows]
        cols["labels"] = [r.get("labels") for r in rows]
        pq.write_table(pa.table(cols), path)
        return len(rows)


def _csv_row(r: dict) -> list:
    c = r["config"]
    return [c["domain"], c["agent"], repr(c["rho_tp"]), repr(c["rho_tn"]), c["seed"], c["steps"], r["finished"],
            repr(r["wall_s"]), r["counts"], r["version"], json.dumps(r["episode_ends"]),
            json.dumps(r.get("restarts", [])), r["key"], r.get("platform", ""), c.get("variant", ""),
            r.get("overflow", 0), "" if r.get("cpu_s") is None else repr(r["cpu_s"]),
            repr(float(c.get("label_budget", 1.0))), c.get("query", ""), "" if r.get("labels") is None else r["labels"]]


def append_csv_export(path, records) -> None:
    """Append records to a CSV export (written with its header if new or empty), each
    row flushed to disk before returning: the side file of trials a store refused."""
    path = pathlib.Path(path)
    new = not path.exists() or path.stat().st_size == 0
    try:
        with open(path, "a", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            if new:
                w.writerow(_EXPORT_COLUMNS)
            w.writerows(_csv_row(r) for r in records)
            f.flush()
            os.fsync(f.fileno())
    except OSError:
        if new:   # a side file that could not even take its header holds nothing: not left behind
            path.unlink(missing_ok=True)
        raise


_MAX_FIELD = 64 * 1024 * 1024   # an episode_ends list of a very long trial fits easily


def _typed(value, kind, name):
    """``value`` if SQLite gave it as ``kind`` (int: not a bool; float: an int is widened)."""
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ValueError(f"{name} must be {'text' if kind is str else 'a number' if kind is float else 'an integer'}, "
                         f"got {value!r}"[:160])
    return value


def _record_of_row(row) -> dict:
    (key, domain, agent, rho_tp, rho_tn, seed, steps, finished, ends, wall_s, counts, version, restarts, plat,
     variant, overflow, cpu_s, label_budget, query, labels) = row
    config = {"domain": _typed(domain, str, "domain"), "agent": _typed(agent, str, "agent"),
              "rho_tp": _typed(rho_tp, float, "rho_tp"), "rho_tn": _typed(rho_tn, float, "rho_tn"),
              "seed": _typed(seed, int, "seed"), "steps": _typed(steps, int, "steps"),
              "variant": _typed(variant, str, "variant"), "label_budget": _typed(label_budget, float, "label_budget"),
              "query": _typed(query, str, "query")}
    rec = {"key": _typed(key, str, "key"), "config": config, "finished": _typed(finished, int, "finished"),
           "episode_ends": int_list(_typed(ends, str, "episode_ends"), "episode_ends"),
           "restarts": int_list(_typed(restarts, str, "restarts"), "restarts"),
           "wall_s": _typed(wall_s, float, "wall_s"), "counts": _typed(counts, str, "counts"),
           "version": _typed(version, str, "version"), "platform": _typed(plat, str, "platform"),
           "overflow": _typed(overflow, int, "overflow"),
           "cpu_s": None if cpu_s is None else _typed(cpu_s, float, "cpu_s"),
           "labels": None if labels is None else _typed(labels, int, "labels")}
    check_record(rec)
    return rec


def read_csv_export(path) -> list[dict]:
    """The trial records of a CSV written by :meth:`Store.export_csv`, as
    :meth:`Store.records` gave them (floats round-trip exactly: they are written with
    ``repr``).  Raises StoreError naming the file (and line) for a missing file, a file
    that is not UTF-8 text, a missing column, or a row that is not a record this code
    could have written (unknown domain or agent, rho outside [0, 1] or NaN, a seed or
    steps out of range, episode ends that are not increasing steps of the trial, a key
    that names another configuration, a NUL byte); an export from before restarts and
    keys were written is refused (its trials cannot be told apart from another code's).
    An export from before the platform was written (0.4.0) reads with platform ''."""
    path = pathlib.Path(path)
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as e:
        raise StoreError(f"export {path} cannot be read: {e.strerror}") from None
    limit = csv.field_size_limit()
    csv.field_size_limit(_MAX_FIELD)
    line = 1
    try:
        with f:
            reader = csv.DictReader(f)
            missing = [c for c in _EXPORT_COLUMNS if c not in (reader.fieldnames or []) and c not in _OPTIONAL_COLUMNS]
            if missing:
                raise StoreError(f"{path} is not a trial export of this version (no column {', '.join(missing)})")
            out = []
            for line, row in enumerate(reader, start=2):
                try:
                    if None in row or any(v is None for v in row.values()):
                        raise ValueError(f"{len(reader.fieldnames or ())} fields expected")
                    if any("\x00" in v for v in row.values()):
                        raise ValueError("a field holds a NUL byte")
                    config = {"domain": row["domain"], "agent": row["agent"], "rho_tp": float(row["rho_tp"]),
                              "rho_tn": float(row["rho_tn"]), "seed": int(row["seed"]), "steps": int(row["steps"]),
                              "variant": row.get("variant") or "",
                              "label_budget": float(row.get("label_budget") or 1.0), "query": row.get("query") or ""}
                    rec = {"key": row["key"], "config": config, "finished": int(row["finished"]),
                           "episode_ends": int_list(row["episode_ends"], "episode_ends"),
                           "restarts": int_list(row["restarts"], "restarts"),
                           "wall_s": float(row["wall_s"]), "counts": row["counts"], "version": row["version"],
                           "platform": row.get("platform") or "", "overflow": int(row.get("overflow") or 0),
                           "cpu_s": float(row["cpu_s"]) if row.get("cpu_s") else None,
                           "labels": int(row["labels"]) if row.get("labels") else None}
                except (TypeError, ValueError, RecursionError) as e:   # json.JSONDecodeError is a ValueError
                    raise StoreError(f"{path} line {line}: not a trial record ({e})") from None
                try:
                    check_record(rec)
                except ValueError as e:
                    raise StoreError(f"{path} line {line}: {e}") from None
                out.append(rec)
    except UnicodeDecodeError as e:
        raise StoreError(f"{path} is not UTF-8 text (byte {e.start} of a line after line {line})") from None
    except csv.Error as e:
        raise StoreError(f"{path} line {line + 1}: not CSV ({e})") from None
    finally:
        csv.field_size_limit(limit)
    return out


def read_records(paths, differing: list) -> list[dict]:
    """The trials of one or more stores (SQLite, or CSV exports of one: ``*.csv``), each
    key once.  A key is a configuration and the code that ran it, so a key stored twice
    on one platform must hold the same record (trials are pure functions of their key);
    where such records differ the stores are not the same computation, and this raises
    rather than pick one.  Records of other platforms (or that do not say theirs) may
    differ: the first is kept and the pair appended to ``differing``."""
    from .analysis import same_platform

    seen: dict[str, tuple] = {}
    out = []
    for path in map(pathlib.Path, paths):
        if path.suffix.lower() == ".csv":
            stored = read_csv_export(path)
        else:
            with Store(path, readonly=True) as store:
                stored = store.records()
        for r in stored:
            if r["key"] in seen:
                first, where = seen[r["key"]]
                if (first["finished"], first["episode_ends"]) != (r["finished"], r["episode_ends"]):
                    if not same_platform(first, r):
                        differing.append((r, first))
                        continue
                    c = r["config"]
                    raise StoreError(f"{path} and {where} hold different records for the same trial "
                                     f"({c['domain']} {c['agent']} rho=({c['rho_tp']}, {c['rho_tn']}) "
                                     f"seed {c['seed']}, {c['steps']} steps, code {r.get('version')})")
                continue
            seen[r["key"]] = (r, path)
            out.append(r)
    return out
