"""Faults and bad input (docs/faults.md): a killed sweep leaves no process, bad values are
one-line errors that write nothing, read-only commands never change what they read, a
trial the store refuses is kept, and the public maths refuses inputs it cannot use."""

from __future__ import annotations

import csv
import json
import os
import pathlib
import signal
import socket
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from ktdfb.frontends.cli import main
from ktdfb.experiments.backends import UnsavedTrials, run_sweep, unsaved_path
from ktdfb.experiments.runner import TrialConfig
from ktdfb.experiments.store import Store, StoreError, read_csv_export

CLI = [sys.executable, "-m", "ktdfb.frontends.cli"]


def _one_line_error(e, capsys, code):
    """The SystemExit ``e`` is exit status ``code`` with one line on stderr (or as its message)."""
    err = capsys.readouterr().err
    text = err if err.strip() else str(e.value)
    assert e.value.code == code or (code == 1 and isinstance(e.value.code, str)), (e.value.code, text)
    assert len(text.strip().splitlines()) == 1, text
    return text


def _listing(folder: pathlib.Path):
    return sorted((p.name, p.stat().st_size, p.read_bytes()) for p in folder.iterdir() if p.is_file())


def _stored(tmp_path, cfgs, name="s.sqlite"):
    path = tmp_path / name
    with Store(path) as st:
        run_sweep(cfgs, store=st, jobs=1, quiet=True)
    return path


# ------------------------------------------------------------ killed sweeps


def _children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (Linux /proc)."""
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in pathlib.Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = (task / "children").read_text().split()
            except OSError:
                continue
            for k in map(int, kids):
                if k not in out:
                    out.add(k)
                    todo.append(k)
    return out


def _alive(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")      # a zombie has exited (its new parent reaps it)


@pytest.mark.skipif(not pathlib.Path("/proc/self/task").is_dir(), reason="needs Linux /proc to follow PIDs")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL], ids=lambda s: s.name)
def test_killing_a_sweep_leaves_no_process_of_it(tmp_path, sig):
    store = tmp_path / "k.sqlite"
    # the driver starts with SIGINT's default disposition: a suite run in the background of a
    # non-interactive shell inherits SIGINT ignored, which a child would inherit too
    proc = subprocess.Popen(CLI + ["run", "pendulum", "ktd-fb", "--steps", "200000", "--trials", "6", "--jobs", "2",
                                   "--store", str(store), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        t0 = time.time()
        kids = set()
        while len(kids) < 3 and time.time() - t0 < 60:    # two workers and the resource tracker
            time.sleep(0.2)
            kids = _children(proc.pid)
        assert len(kids) >= 2, f"the sweep started no workers: {proc.stderr.read1().decode() if proc.poll() else ''}"
        time.sleep(2.0)                                    # the workers are inside their trials
        kids = _children(proc.pid)
        proc.send_signal(sig)
        # generous limits: on a loaded machine the workers' shutdown takes its time; what is
        # checked is that none is left, not how fast
        proc.wait(60)
        deadline = time.time() + 30.0
        while time.time() < deadline and any(_alive(k) for k in kids):
            time.sleep(0.1)
        left = [k for k in kids if _alive(k)]
        assert not left, f"still running 30 s after {sig.name} of the driver: {left}"
        if sig != signal.SIGKILL:      # it said what it kept, in one line, and the store is usable
            err = proc.stderr.read().decode().strip().splitlines()
            assert proc.returncode == 130 and len(err) == 1 and "run the same command again to resume" in err[0]
            with Store(store, readonly=True) as st:
                assert st.records() == []
    finally:
        for k in _children(proc.pid) | {proc.pid}:
            try:
                os.kill(k, signal.SIGKILL)
            except OSError:
                pass
        proc.wait(10)


# ------------------------------------------------------------ bad values


@pytest.mark.parametrize("argv", [
    ["run", "pendulum", "ktd", "--rho-tp", "nan"],
    ["run", "pendulum", "ktd", "--rho-tn", "nan"],
    ["run", "pendulum", "ktd", "--rho-tp", "inf"],
    ["live", "pendulum", "--steps-per-second", "nan"],
    ["run", "pendulum", "ktd", "--seed", str(2**63)],
    ["run", "pendulum", "ktd", "--seed", str(2**63 - 1), "--trials", "2"],
    ["run", "pendulum", "ktd", "--address", "notaurl"],
    ["run", "pendulum", "ktd", "--address", "tcp://host:notaport"],
])
def test_bad_values_are_one_line_errors_that_create_no_store(tmp_path, capsys, argv):
    store = tmp_path / "n.sqlite"
    with pytest.raises(SystemExit) as e:
        main(argv + ["--store", str(store)])
    _one_line_error(e, capsys, 2)
    assert not store.exists()


def test_a_seed_beyond_64_bits_is_refused_before_the_trial_runs():
    with pytest.raises(ValueError, match=r"seed must be an integer in \[0, 2\*\*63 - 1\]"):
        TrialConfig.of("pendulum", "ktd", seed=2**63).validate()


def test_an_address_where_nothing_listens_fails_fast_in_one_line(tmp_path, capsys, monkeypatch):
    # "Fast" without a clock: the refused TCP probe answers before any Dask client (whose
    # connect waits out its own timeout) is built.
    distributed = pytest.importorskip("dask.distributed")

    def no_client(*args, **kwargs):
        raise AssertionError("a Dask client was built for an address where nothing listens")

    monkeypatch.setattr(distributed, "Client", no_client)
    with socket.socket() as s:      # a port that was free a moment ago
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    store = tmp_path / "n.sqlite"
    with pytest.raises(SystemExit) as e:
        main(["run", "pendulum", "ktd", "--steps", "10", "--trials", "1", "--quiet",
              "--address", f"tcp://127.0.0.1:{port}", "--store", str(store)])
    text = _one_line_error(e, capsys, 1)
    assert "no scheduler answers there" in text and not store.exists()


# ------------------------------------------------------------ the live command's address


def test_live_binds_before_it_prints_or_stores_anything(tmp_path, capsys):
    pytest.importorskip("uvicorn")
    store = tmp_path / "live.sqlite"
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(SystemExit) as e:
            main(["live", "pendulum", "--port", str(port), "--store", str(store)])
        err = _one_line_error(e, capsys, 1)
    assert f"cannot listen on 127.0.0.1 port {port}" in err and "open http" not in err
    assert not store.exists()
    with pytest.raises(SystemExit) as e:
        main(["live", "pendulum", "--host", "256.1.1.1", "--store", str(store)])
    assert "--host '256.1.1.1' is not an address" in _one_line_error(e, capsys, 2) and not store.exists()


def test_a_remote_host_needs_allow_remote_and_warns(tmp_path, capsys):
    pytest.importorskip("uvicorn")
    store = tmp_path / "live.sqlite"
    with pytest.raises(SystemExit) as e:
        main(["live", "pendulum", "--host", "0.0.0.0", "--store", str(store)])
    assert "--allow-remote" in _one_line_error(e, capsys, 2) and not store.exists()
    with socket.socket() as busy:   # allowed: the warning, then (the port being taken) the bind error
        busy.bind(("0.0.0.0", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(SystemExit):
            main(["live", "pendulum", "--host", "0.0.0.0", "--allow-remote", "--port", str(port),
                  "--store", str(store)])
    err = capsys.readouterr().err
    assert "warning" in err and "not encrypted" in err and "token" in err and not store.exists()


# ------------------------------------------------------------ read-only commands


def test_read_only_commands_change_and_create_nothing(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    data = tmp_path / "data"
    data.mkdir()
    path = _stored(data, [TrialConfig.of("pendulum", "ktd", seed=s, steps=2000) for s in range(2)])
    before = _listing(data)
    assert main(["report", "--store", str(path), "--out", str(tmp_path / "rep")]) == 0
    assert main(["export", "--store", str(path), "--out", str(tmp_path / "t.csv")]) == 0
    with pytest.raises(SystemExit, match="no session 'x'"):
        main(["replay", "x", "--store", str(path)])
    assert _listing(data) == before          # no -wal, no -shm, the same bytes
    # a file that is not a store: refused, left as it was (empty, not a new database)
    empty = data / "empty.sqlite"
    empty.touch()
    for argv in (["report", "--store", str(empty), "--out", str(tmp_path / "rep2")],
                 ["export", "--store", str(empty), "--out", str(tmp_path / "e.csv")]):
        capsys.readouterr()
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert "not a ktdfb store" in _one_line_error(e, capsys, 1)
    assert empty.stat().st_size == 0 and sorted(p.name for p in data.iterdir()) == ["empty.sqlite", "s.sqlite"]
    assert not (tmp_path / "rep2").exists() and not (tmp_path / "e.csv").exists()


def _reseeded(rec, seed):
    """``rec`` as the record of another seed (its key names its configuration)."""
    key = json.loads(rec["key"]) | {"seed": seed}
    return {**rec, "config": {**rec["config"], "seed": seed}, "key": json.dumps(key, sort_keys=True)}


def test_a_store_is_read_while_a_writer_has_it_open(tmp_path):
    path = _stored(tmp_path, [TrialConfig.of("pendulum", "ktd", seed=0, steps=50)])
    with Store(path) as writer:                   # its -wal exists: read through the shared mode
        with Store(path, readonly=True) as reader:
            assert len(reader.records()) == 1
            writer.put(_reseeded(writer.records()[0], 2))
            assert len(reader.records()) == 2
    with Store(path, readonly=True) as reader:    # nobody has it open: read as immutable
        n = len(reader.records())
        with Store(path) as writer:               # a writer comes meanwhile: read again, shared
            writer.put(_reseeded(writer.records()[0], 3))
            assert len(reader.records()) == n + 1


def test_read_only_commands_work_on_a_read_only_file_system(tmp_path):
    pytest.importorskip("matplotlib")
    if sys.platform != "linux" or subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode:
        pytest.skip("needs Linux mount namespaces (unshare -m) to mount a read-only folder")
    data = tmp_path / "ro"
    data.mkdir()
    path = _stored(data, [TrialConfig.of("pendulum", "ktd", seed=0, steps=2000)])
    cmd = " && ".join([f"mount --bind {data} {data}", f"mount -o remount,bind,ro {data}",
                       f"! touch {data}/probe 2>/dev/null",
                       " ".join(CLI + ["report", "--store", str(path), "--out", str(tmp_path / "rep")]),
                       " ".join(CLI + ["export", "--store", str(path), "--out", str(tmp_path / "t.csv")])])
    r = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "wrote 1 trials" in r.stdout and (tmp_path / "rep" / "table2.md").exists()


def test_export_refuses_to_write_over_its_own_store(tmp_path, capsys):
    path = _stored(tmp_path, [TrialConfig.of("pendulum", "ktd", seed=0, steps=50)], name="runs.csv")
    before = path.read_bytes()
    with pytest.raises(SystemExit) as e:
        main(["export", "--store", str(path), "--out", str(path)])
    assert "would destroy an input" in _one_line_error(e, capsys, 2) and path.read_bytes() == before
    with pytest.raises(SystemExit):
        main(["export", "--store", str(path), "--out", str(tmp_path / "." / "runs.csv")])
    assert path.read_bytes() == before


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_a_damaged_store_is_refused_in_one_line_and_left_as_it_was(tmp_path, capsys, damage):
    path = _stored(tmp_path, [TrialConfig.of("pendulum", "ktd", seed=s, steps=50) for s in range(40)])   # ~6 pages
    data = path.read_bytes()
    path.write_bytes(os.urandom(8192) if damage == "garbage" else data[:len(data) // 2])
    before = _listing(tmp_path)
    for argv, code in [(["run", "pendulum", "ktd", "--steps", "50", "--trials", "1", "--jobs", "1", "--quiet"], 1),
                       (["report", "--out", str(tmp_path / "rep")], 1),
                       (["export", "--out", str(tmp_path / "x.csv")], 1)]:
        with pytest.raises(SystemExit) as e:
            main(argv + ["--store", str(path)])
        assert str(path) in _one_line_error(e, capsys, code)
    assert _listing(tmp_path) == before and not (tmp_path / "rep").exists()


def test_two_runs_on_one_store_lose_and_duplicate_nothing(tmp_path):
    path = tmp_path / "s.sqlite"
    argv = ["run", "pendulum", "ktd", "--steps", "300", "--jobs", "1", "--quiet", "--store", str(path)]
    procs = [subprocess.Popen(CLI + argv + ["--seed", str(first), "--trials", "6"], stderr=subprocess.PIPE)
             for first in (0, 3)]                 # seeds 3-5 in both
    for p in procs:
        assert p.wait(300) == 0, p.stderr.read().decode()
    with Store(path, readonly=True) as st:
        recs = st.records()
    assert sorted(r["config"]["seed"] for r in recs) == list(range(9))
    serial = tmp_path / "serial.sqlite"
    with Store(serial) as st:
        run_sweep([TrialConfig.of("pendulum", "ktd", seed=s, steps=300) for s in range(9)], store=st, jobs=1, quiet=True)
        want = st.records()
    assert [(r["key"], r["episode_ends"]) for r in recs] == [(r["key"], r["episode_ends"]) for r in want]


def test_a_store_another_process_is_creating_is_opened_not_refused(tmp_path):
    # the file exists, in WAL mode, but its creator has not yet committed its tables
    path = tmp_path / "s.sqlite"
    creator = sqlite3.connect(path)
    creator.execute("PRAGMA journal_mode=WAL")
    assert path.stat().st_size > 0
    with Store(path, timeout=5) as st:
        assert st.records() == []
    creator.close()
    # an SQLite file with tables of its own is still no store
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as con:
        con.execute("CREATE TABLE t (x)")
    with pytest.raises(StoreError, match="not a ktdfb store"):
        Store(other)


def test_a_new_store_is_made_whole_even_without_hard_links(tmp_path, monkeypatch):
    made = []
    real_link = os.link
    monkeypatch.setattr(os, "link", lambda src, dst: made.append(pathlib.Path(dst)) or real_link(src, dst))
    with Store(tmp_path / "a.sqlite") as st:
        assert st.records() == []
    assert made == [tmp_path / "a.sqlite"]

    def no_link(src, dst):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_link)
    with Store(tmp_path / "b.sqlite") as st:            # made in place instead
        assert st.records() == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.sqlite", "b.sqlite"]   # no temporary file left


def test_a_writer_removes_what_a_killed_creator_left_and_nothing_else(tmp_path):
    from ktdfb.experiments.store import STALE_TEMPORARY_S

    path = tmp_path / "s[1].sqlite"                    # glob characters in the name
    dead = [tmp_path / f".s[1].sqlite.4242.17.new{x}" for x in ("", "-wal", "-shm")]
    live = tmp_path / ".s[1].sqlite.4343.18.new"       # a creator at work right now
    other = tmp_path / ".t.sqlite.4242.17.new"         # another store's
    for f in dead + [live, other]:
        f.write_bytes(b"x")
    old = time.time() - 2 * STALE_TEMPORARY_S
    for f in dead + [other]:
        os.utime(f, (old, old))
    with Store(path) as st:
        assert st.records() == []
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, live.name, other.name])


def test_two_writers_migrating_one_store_at_once_add_each_column_once(tmp_path):
    import threading
    path = _stored(tmp_path, [TrialConfig.of("pendulum", "ktd", seed=0, steps=50)])
    with sqlite3.connect(path) as con:
        con.execute("ALTER TABLE trials DROP COLUMN cpu_s")          # a store from before cpu_s
    first = sqlite3.connect(path, isolation_level=None)
    first.execute("BEGIN IMMEDIATE")                                 # a writer midway through its migration
    first.execute("ALTER TABLE trials ADD COLUMN cpu_s REAL DEFAULT NULL")
    opened = []

    def second():
        try:
            with Store(path, timeout=10) as st:
                opened.append(st.records())
        except StoreError as e:
            opened.append(e)

    t = threading.Thread(target=second)
    t.start()
    time.sleep(0.5)
    assert t.is_alive()                       # waiting for the first writer's lock
    first.execute("COMMIT")
    first.close()
    t.join(20)
    assert len(opened) == 1 and isinstance(opened[0], list), opened
    assert [r["config"]["seed"] for r in opened[0]] == [0]


# ------------------------------------------------------------ CSV exports as input


def _export_rows(tmp_path):
    path = _stored(tmp_path, [TrialConfig.of("pendulum", "ktd", seed=0, steps=2000)])
    out = tmp_path / "good.csv"
    with Store(path, readonly=True) as st:
        st.export_csv(out)
    with open(out, newline="") as f:
        return list(csv.reader(f))


def _edit(rows, column, value):
    i = rows[0].index(column)
    return [rows[0], rows[1][:i] + [value] + rows[1][i + 1:]]


@pytest.mark.parametrize("column,value,match", [
    ("episode_ends", "[1.5, 2]", "episode_ends must be a JSON list of integers"),
    ("episode_ends", '{"a": 1}', "episode_ends must be a JSON list of integers"),
    ("steps", "-300", "steps must be positive"),
    ("rho_tp", "nan", r"rho_tp must be in \[0, 1\]"),
    ("agent", "dqn", "agent must be one of"),
    ("domain", "cartpole", "domain must be one of"),
    ("counts", "fail\x00ures", "NUL byte"),
    ("seed", str(2**63), "seed must be in"),
    ("wall_s", "inf", "wall_s must be a finite number"),
    ("cpu_s", "-1.0", "cpu_s must be empty or a finite number"),
    ("key", "{}", "key does not name this row's configuration"),
])
def test_report_refuses_a_bad_csv_row_in_one_line(tmp_path, capsys, column, value, match):
    rows = _export_rows(tmp_path)
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as f:
        csv.writer(f).writerows(_edit(rows, column, value))
    with pytest.raises(StoreError, match=match):
        read_csv_export(bad)
    with pytest.raises(SystemExit) as e:
        main(["report", "--store", str(bad), "--out", str(tmp_path / "rep")])
    assert "bad.csv line 2" in _one_line_error(e, capsys, 1) and not (tmp_path / "rep").exists()


def test_report_refuses_a_csv_that_is_not_utf8_and_reads_long_fields(tmp_path, capsys):
    rows = _export_rows(tmp_path)
    bad = tmp_path / "bad.csv"
    with open(bad, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    bad.write_bytes(bad.read_bytes().replace(b"pendulum", b"pendul\xffm", 1))
    with pytest.raises(SystemExit) as e:
        main(["report", "--store", str(bad), "--out", str(tmp_path / "rep")])
    assert "is not UTF-8 text" in _one_line_error(e, capsys, 1)
    # a field over csv's default 128 KB limit: a long trial's episode ends
    long_ = tmp_path / "long.csv"
    rec = read_csv_export(tmp_path / "good.csv")[0]
    ends = list(range(1, 40001))
    key = json.loads(rec["key"]) | {"steps": 40000}
    row = _edit(_edit(_edit(_edit(rows, "episode_ends", json.dumps(ends)), "steps", "40000"),
                      "finished", str(len(ends))), "key", json.dumps(key, sort_keys=True))
    with open(long_, "w", newline="") as f:
        csv.writer(f).writerows(row)
    assert len(json.dumps(ends)) > 128 * 1024 and read_csv_export(long_)[0]["episode_ends"] == ends


# ------------------------------------------------------------ store faults mid-run


def _cfgs():
    return [TrialConfig.of("pendulum", "ktd", seed=s, steps=60) for s in range(3)]


def test_a_store_locked_past_its_timeout_loses_no_trial(tmp_path):
    path = tmp_path / "s.sqlite"
    Store(path).close()
    other = sqlite3.connect(path)
    other.execute("BEGIN EXCLUSIVE")        # another writer holds the lock for the whole sweep
    try:
        with Store(path, timeout=0.2) as st:
            with pytest.raises(UnsavedTrials, match=r"refused 3 finished trial\(s\) .*locked.*3 are in") as e:
                run_sweep(_cfgs(), store=st, jobs=1, quiet=True)
    finally:
        other.rollback()
        other.close()
    side = unsaved_path(path)
    assert e.value.side_path == side and len(e.value.results) == 3
    assert sorted(read_csv_export(side), key=lambda r: r["key"]) == sorted(e.value.results.values(),
                                                                           key=lambda r: r["key"])


@pytest.mark.parametrize("error", [sqlite3.DatabaseError("database disk image is malformed"),
                                   sqlite3.OperationalError("database or disk is full")], ids=["corrupt", "full"])
def test_a_store_that_fails_mid_run_keeps_the_trial_beside_it(tmp_path, capsys, monkeypatch, error):
    path = tmp_path / "s.sqlite"
    real_put, calls = Store.put, []

    def put(self, record):                   # the first write succeeds, then the file fails
        calls.append(record["key"])
        if len(calls) > 1:
            raise error
        real_put(self, record)

    monkeypatch.setattr(Store, "put", put)
    with pytest.raises(SystemExit) as e:
        main(["run", "pendulum", "ktd", "--steps", "60", "--trials", "3", "--jobs", "1", "--quiet",
              "--store", str(path)])
    out = capsys.readouterr()
    msg = str(e.value)
    monkeypatch.setattr(Store, "put", real_put)
    with Store(path, readonly=True) as st:
        kept = st.records() + read_csv_export(unsaved_path(path))
    if "full" in str(error):   # a full disk stops the sweep at once: the third trial is never computed
        assert e.value.code == msg and "is full" in msg and "2 finished trial(s) are held (1 in the store, 1 in" in msg
        assert len(calls) == 2 and sorted(r["config"]["seed"] for r in kept) == [0, 1]
        return
    assert e.value.code == msg and "refused 2 finished trial(s)" in msg and str(unsaved_path(path)) in msg
    assert "warning" in out.err and "written to" in out.err
    assert len(kept) == 3 and sorted(r["config"]["seed"] for r in kept) == [0, 1, 2]


# ------------------------------------------------------------ the live server


def _live():
    pytest.importorskip("starlette")
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from test_live import _runner

    from ktdfb.frontends.live.harness import serving as _server

    return _runner, _server


def test_live_server_answers_hostile_clients_without_tracebacks(capfd):
    websockets = pytest.importorskip("websockets.sync.client")
    import urllib.request

    from websockets.exceptions import ConnectionClosed

    _runner, _server = _live()
    runner = _runner()
    with _server(runner) as (url, port):
        base = f"ws://127.0.0.1:{port}/ws?token="
        for bad in ("guess", "%C3%A9t%C3%A9", "%FF"):            # wrong, non-ASCII, not UTF-8
            with websockets.connect(base + bad) as ws:
                with pytest.raises(ConnectionClosed) as closed:
                    ws.recv(timeout=5)
            assert closed.value.rcvd.code == 4401
        with websockets.connect(base + runner.token) as ws:
            ws.send(b"\x00\x01binary")
            replies = [json.loads(ws.recv(timeout=10)) for _ in range(3)]   # history, frame, the error
            err = [r for r in replies if r["type"] == "error"]
            assert err and "binary" in err[0]["message"]
            ws.send(json.dumps({"type": "pause", "token": "s\u00e9cret"}))
            while (r := json.loads(ws.recv(timeout=10)))["type"] in ("frame", "history"):
                pass
            assert r["type"] == "error" and "token" in r["message"]
            ws.send(json.dumps({"type": "pause", "token": runner.token}))   # the connection still works
            while (r := json.loads(ws.recv(timeout=10)))["type"] in ("frame", "history"):
                pass
            assert r == {"type": "ack", "state": {"paused": True, "sps": 5.0, "control": 1}}
        with urllib.request.urlopen(url) as resp:
            h = resp.headers
        csp = h["Content-Security-Policy"]
        assert "connect-src 'self'" in csp and "ws:" not in csp
        assert h["X-Content-Type-Options"] == "nosniff" and h["Referrer-Policy"] == "no-referrer"
    logged = capfd.readouterr()
    assert "Traceback" not in logged.err + logged.out


# ------------------------------------------------------------ the public maths


def test_ktd_update_refuses_a_covariance_it_cannot_use():
    from ktdfb.maths.ktd import ktd_update

    mu, h = np.zeros(3), np.ones(3)
    for Sigma, match in [(-np.eye(3), "positive semi-definite"),
                         (np.array([[1.0, 2, 0], [2, 1, 0], [0, 0, 1]]), "positive semi-definite"),
                         (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "symmetric"),
                         (np.full((3, 3), np.nan), "finite")]:
        with pytest.raises(ValueError, match=match):
            ktd_update(mu, Sigma, h, 1.0, 1.0)
    for q in (-5.0, float("nan"), float("inf"), True):
        with pytest.raises(ValueError, match="Sigma_w"):
            ktd_update(mu, np.eye(3), h, 1.0, 1.0, Sigma_w=q)
    m0, S0 = ktd_update(mu, np.eye(3), h, 1.0, 1.0, Sigma_w=0.0)     # 0 is no noise, as before
    m1, S1 = ktd_update(mu, np.eye(3), h, 1.0, 1.0)
    assert np.array_equal(m0, m1) and np.array_equal(S0, S1)


def test_feedback_update_refuses_bad_accuracy_and_covariance():
    from ktdfb.maths.feedback import feedback_update

    mu, Phi = np.zeros(3), np.eye(3)
    for kw, match in [({"rho_tp": True}, "rho_tp must be a number"), ({"rho_tn": np.bool_(True)}, "rho_tn"),
                      ({"rho_tp": float("nan")}, "rho_tp")]:
        args = {"rho_tp": 0.9, "rho_tn": 0.9} | kw
        with pytest.raises(ValueError, match=match):
            feedback_update(mu, np.eye(3), Phi, 0, True, **args)
    with pytest.raises(ValueError, match="Sigma must be positive definite"):
        feedback_update(mu, -np.eye(3), Phi, 0, True, 0.9, 0.9)
    # every 2 x 2 minor >= 0, but indefinite along e_0 - e_1 and e_0 - e_2
    C = np.array([[1.0, 0.99, 0.99], [0.99, 1.0, -0.99], [0.99, -0.99, 1.0]])
    assert np.linalg.eigvalsh(C).min() < 0
    with pytest.raises(ValueError, match="Sigma must be positive definite: D_a Phi_s Sigma"):
        feedback_update(mu, C, Phi, 0, True, 0.9, 0.9)
    with pytest.raises(ValueError, match="linearly independent"):
        feedback_update(mu, np.eye(3), np.array([[1.0, 0, 0], [1.0, 0, 0], [0, 0, 1]]), 0, True, 0.9, 0.9)


def test_complement_moments_of_an_empty_region_is_an_error():
    from ktdfb.maths.tmvn import complement_moments

    with pytest.raises(ValueError, match="every bound is -inf"):
        complement_moments([0.0, 0.0], np.eye(2), [-np.inf, -np.inf])
    with pytest.raises(ValueError, match=r"every bound is -inf \(item 1\)"):
        complement_moments(np.zeros((2, 2)), np.stack([np.eye(2)] * 2), [[0.0, -np.inf], [-np.inf, -np.inf]])
    m = complement_moments([0.0, 0.0], np.eye(2), [0.0, -np.inf])     # one free coordinate: y_0 < 0
    assert abs(m.prob - 0.5) < 1e-12 and np.isfinite(m.mean).all()


def test_every_promise_in_docs_faults_names_a_test_that_exists():
    import re

    root = pathlib.Path(__file__).resolve().parents[1]
    text = (root / "docs" / "faults.md").read_text()
    named = re.findall(r"`(?:(tests/\w+\.py)::)?(test_\w+)`", text)
    assert len(named) >= 15
    for file, name in named:
        source = (root / (file or "tests/test_faults.py")).read_text()
        assert re.search(rf"^def {name}\(", source, re.M), f"docs/faults.md names {file or 'test_faults.py'}::{name}"
