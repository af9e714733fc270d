"""An embedded SQLite store of finished trials and live sessions (WAL; one writer).

One row per finished trial, written in one transaction, keyed by the trial's
configuration: a sweep that is killed (SIGKILL included) and restarted finds exactly
the trials that finished, and never a half-written one.

Live sessions (:mod:`ktdfb.live`): one row per session (its configuration, and at the
end its step count and final posterior), one row per labelled step (step, state,
action, label, wall-clock times), written as each step closes.
"""

from __future__ import annotations

import csv
import io
import json
import os
import pathlib
import sqlite3
import time

import numpy as np

__all__ = ["Store", "StoreError", "check_store_path", "read_csv_export"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS trials (
    key TEXT PRIMARY KEY,
    domain TEXT NOT NULL, agent TEXT NOT NULL, rho_tp REAL NOT NULL, rho_tn REAL NOT NULL,
    seed INTEGER NOT NULL, steps INTEGER NOT NULL,
    finished INTEGER NOT NULL, episode_ends TEXT NOT NULL, wall_s REAL NOT NULL,
    counts TEXT NOT NULL, version TEXT NOT NULL, restarts TEXT NOT NULL DEFAULT '[]',
    platform TEXT NOT NULL DEFAULT ''
)
"""
_SESSION_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS sessions (
        id TEXT PRIMARY KEY, config TEXT NOT NULL, created REAL NOT NULL,
        steps INTEGER, finished INTEGER, final BLOB, version TEXT NOT NULL)""",
    """CREATE TABLE IF NOT EXISTS session_labels (
        session TEXT NOT NULL, step INTEGER NOT NULL, state TEXT NOT NULL, action INTEGER NOT NULL,
        label INTEGER NOT NULL, label_wall REAL NOT NULL, closed_wall REAL,
        PRIMARY KEY (session, step))""",
)
# explicit column order (a store migrated by ALTER TABLE has restarts and platform last as well)
_SELECT = ("key, domain, agent, rho_tp, rho_tn, seed, steps, finished, episode_ends, wall_s, counts, version, "
           "restarts, platform")
_COLUMNS = ("domain", "agent", "rho_tp", "rho_tn", "seed", "steps", "finished", "wall_s", "counts", "version")
# an export holds every field of a record, so read_csv_export gives back what the store held
_EXPORT_COLUMNS = _COLUMNS + ("episode_ends", "restarts", "key", "platform")
# absent from the exports of sessions 6-7 (written before records said their platform): read as ''
_OPTIONAL_COLUMNS = ("platform",)


class StoreError(ValueError):
    """The store cannot be opened or written."""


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


class Store:
    """Trials on disk at ``path`` (created if absent)."""

    def __init__(self, path):
        self.path = check_store_path(path)
        try:
            # one writer at a time, but not always on the creating thread (the live
            # server writes from its event loop's thread)
            self.conn = sqlite3.connect(self.path, timeout=30.0, check_same_thread=False)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute(_SCHEMA)
            cols = {row[1] for row in self.conn.execute("PRAGMA table_info(trials)")}
            if "restarts" not in cols:   # a store written before forced restarts were recorded
                self.conn.execute("ALTER TABLE trials ADD COLUMN restarts TEXT NOT NULL DEFAULT '[]'")
            if "platform" not in cols:   # a store written before records said their platform
                self.conn.execute("ALTER TABLE trials ADD COLUMN platform TEXT NOT NULL DEFAULT ''")
            for stmt in _SESSION_SCHEMA:
                self.conn.execute(stmt)
            self.conn.commit()
        except sqlite3.DatabaseError as e:
            raise StoreError(f"store {self.path} cannot be used: {e}") from None

    def close(self) -> None:
        self.conn.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def keys(self) -> set[str]:
        return {k for (k,) in self.conn.execute("SELECT key FROM trials")}

    def put(self, record: dict) -> None:
        """Write one finished trial atomically (one transaction)."""
        c = record["config"]
        with self.conn:
            self.conn.execute(
                f"INSERT OR REPLACE INTO trials ({_SELECT}) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                (record["key"], c["domain"], c["agent"], c["rho_tp"], c["rho_tn"], c["seed"], c["steps"],
                 record["finished"], json.dumps(record["episode_ends"]), record["wall_s"], record["counts"],
                 record["version"], json.dumps(record.get("restarts", [])), record.get("platform", "")))

    def get(self, key: str) -> dict | None:
        row = self.conn.execute(f"SELECT {_SELECT} FROM trials WHERE key = ?", (key,)).fetchone()
        return None if row is None else self._record(row)

    def records(self) -> list[dict]:
        return [self._record(r) for r in self.conn.execute(f"SELECT {_SELECT} FROM trials ORDER BY key")]

    @staticmethod
    def _record(row) -> dict:
        key, domain, agent, rho_tp, rho_tn, seed, steps, finished, ends, wall_s, counts, version, restarts, plat = row
        config = {"domain": domain, "agent": agent, "rho_tp": rho_tp, "rho_tn": rho_tn, "seed": seed, "steps": steps}
        return {"key": key, "config": config, "finished": finished, "episode_ends": json.loads(ends),
                "restarts": json.loads(restarts), "wall_s": wall_s, "counts": counts, "version": version,
                "platform": plat}

    # ------------------------------------------------------------ sessions
    def put_session(self, session_id: str, config: dict, version: str) -> None:
        """Register a new live session (its id must be new)."""
        with self.conn:
            try:
                self.conn.execute("INSERT INTO sessions VALUES (?,?,?,?,?,?,?)",
                                  (session_id, json.dumps(config, sort_keys=True), time.time(), None, None, None,
                                   version))
            except sqlite3.IntegrityError:
                raise StoreError(f"session {session_id!r} already exists in {self.path}") from None

    def add_labels(self, session_id: str, records) -> None:
        """Write labelled steps (``ktdfb.session.StepRecord``) of a session in one transaction."""
        rows = [(session_id, r.step, json.dumps([float(x) for x in r.state]), r.action, int(r.label), r.label_wall,
                 r.closed_wall) for r in records if r.label is not None]
        if rows:
            with self.conn:
                self.conn.executemany("INSERT INTO session_labels VALUES (?,?,?,?,?,?,?)", rows)

    def finish_session(self, session_id: str, steps: int, finished: int, final: dict) -> None:
        """Record the session's length and final posterior (arrays, stored as .npz bytes)."""
        buf = io.BytesIO()
        np.savez(buf, **final)
        with self.conn:
            self.conn.execute("UPDATE sessions SET steps = ?, finished = ?, final = ? WHERE id = ?",
                              (steps, finished, buf.getvalue(), session_id))

    def session(self, session_id: str) -> dict:
        """{'id', 'config', 'created', 'steps', 'finished', 'final' (arrays or None), 'labels'
        ({step: bool}), 'label_rows' (dicts)}; StoreError if absent."""
        row = self.conn.execute("SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchone()
        if row is None:
            known = ", ".join(self.session_ids()) or "none"
            raise StoreError(f"no session {session_id!r} in {self.path} (sessions: {known})")
        sid, config, created, steps, finished, final, version = row
        arrays = None
        if final is not None:
            with np.load(io.BytesIO(final), allow_pickle=False) as f:
                arrays = {k: f[k] for k in f.files}
        rows = [{"step": s, "state": json.loads(st), "action": a, "label": bool(lab), "label_wall": lw,
                 "closed_wall": cw}
                for s, st, a, lab, lw, cw in self.conn.execute(
                    "SELECT step, state, action, label, label_wall, closed_wall FROM session_labels "
                    "WHERE session = ? ORDER BY step", (sid,))]
        return {"id": sid, "config": json.loads(config), "created": created, "steps": steps, "finished": finished,
                "final": arrays, "labels": {r["step"]: r["label"] for r in rows}, "label_rows": rows,
                "version": version}

    def session_ids(self) -> list[str]:
        return [s for (s,) in self.conn.execute("SELECT id FROM sessions ORDER BY created")]

    def export_csv(self, path) -> int:
        """One row per trial, every field of it (episode ends and forced restarts as JSON
        lists, then the key and the platform), so that :func:`read_csv_export` gives the records back
        exactly; returns the row count.  A few kilobytes per hundred trials: small enough
        to keep beside the results, where a store might be lost."""
        rows = self.records()
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(_EXPORT_COLUMNS)
            for r in rows:
                c = r["config"]
                w.writerow([c["domain"], c["agent"], repr(c["rho_tp"]), repr(c["rho_tn"]), c["seed"], c["steps"],
                            r["finished"], repr(r["wall_s"]), r["counts"], r["version"],
                            json.dumps(r["episode_ends"]), json.dumps(r.get("restarts", [])), r["key"],
                            r.get("platform", "")])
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
        pq.write_table(pa.table(cols), path)
        return len(rows)


def read_csv_export(path) -> list[dict]:
    """The trial records of a CSV written by :meth:`Store.export_csv`, as
    :meth:`Store.records` gave them (floats round-trip exactly: they are written with
    ``repr``).  Raises StoreError naming the file for a missing file, a missing column or
    a row that does not parse; an export from before restarts and keys were written is
    refused (its trials cannot be told apart from another code's).  An export from before
    the platform was written (0.4.0, sessions 6-7) reads with platform ''."""
    path = pathlib.Path(path)
    try:
        f = open(path, newline="")
    except OSError as e:
        raise StoreError(f"export {path} cannot be read: {e.strerror}") from None
    with f:
        reader = csv.DictReader(f)
        missing = [c for c in _EXPORT_COLUMNS if c not in (reader.fieldnames or []) and c not in _OPTIONAL_COLUMNS]
        if missing:
            raise StoreError(f"{path} is not a trial export of this version (no column {', '.join(missing)})")
        out = []
        for line, row in enumerate(reader, start=2):
            try:
                config = {"domain": row["domain"], "agent": row["agent"], "rho_tp": float(row["rho_tp"]),
                          "rho_tn": float(row["rho_tn"]), "seed": int(row["seed"]), "steps": int(row["steps"])}
                rec = {"key": row["key"], "config": config, "finished": int(row["finished"]),
                       "episode_ends": json.loads(row["episode_ends"]), "restarts": json.loads(row["restarts"]),
                       "wall_s": float(row["wall_s"]), "counts": row["counts"], "version": row["version"],
                       "platform": row.get("platform") or ""}
            except (TypeError, ValueError) as e:   # json.JSONDecodeError is a ValueError
                raise StoreError(f"{path} line {line}: not a trial record ({e})") from None
            if rec["finished"] != len(rec["episode_ends"]):
                raise StoreError(f"{path} line {line}: finished = {rec['finished']} but "
                                 f"{len(rec['episode_ends'])} episode ends")
            out.append(rec)
    return out
