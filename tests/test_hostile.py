"""Hostile data and hostile neighbours (docs/faults.md, "Hostile input"): a store or an
agent file never makes the package import or call what it names, a page of another
origin cannot drive a live session, no output overwrites an input, a full disk stops a
sweep at once with every finished trial held, sizes are bounded before they are spent,
and every field read from a store, a session or an agent file is checked."""

from __future__ import annotations

import io
import json
import os
import pathlib
import signal
import socket
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
import tracemalloc
import zipfile

import numpy as np
import pytest

from ktdfb.agents import make_agent
from ktdfb.frontends.cli import main
from ktdfb.experiments.backends import run_sweep
from ktdfb.experiments.runner import TrialConfig
from ktdfb.experiments.store import Store, StoreError, read_csv_export
from ktdfb.domains.presets import PRESETS

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from test_faults import _one_line_error as _one_line  # noqa: E402

CLI = [sys.executable, "-m", "ktdfb.frontends.cli"]
HOSTILE = ["os:abort", "tempfile:mkdtemp", "signal:pause", "getpass:getpass"]


def _npz_with(path, src, *, meta=None, arrays=None, drop=()):
    """A copy of the saved agent ``src`` with its meta changed (``meta``: a dict merged in,
    or any JSON value to replace it) and arrays replaced or added."""
    with zipfile.ZipFile(src) as z:
        members = {i.filename[:-4]: np.load(io.BytesIO(z.read(i)), allow_pickle=False) for i in z.infolist()}
    m = json.loads(str(members["meta"]))
    m = {**m, **meta} if isinstance(meta, dict) else (m if meta is None else meta)
    members["meta"] = np.array(json.dumps(m))
    members.update(arrays or {})
    for k in drop:
        members.pop(k)
    np.savez(path, **members)
    return path


def _pendulum_agent(tmp_path, name="good.npz"):
    a = make_agent("ktd", PRESETS["pendulum"].features())
    a.save(tmp_path / name, domain="pendulum")
    return tmp_path / name


def _session_store(tmp_path, *, steps=30, finish=True, name="live.sqlite"):
    """A store with one logged live session of the pendulum (labels on every step)."""
    from ktdfb.runs.session import Session, SessionConfig

    path = tmp_path / name
    cfg = SessionConfig("pendulum", "ktd-fb", seed=3)
    sess = Session(cfg)
    with Store(path) as st:
        st.put_session("S", sess.config_dict(), "0.9.0")
        recs = []
        for _ in range(steps):
            recs.append(sess.step(lambda s, a: bool(a == 1)))
        sess.flush()
        st.add_labels("S", recs)
        if finish:
            buf = io.BytesIO()
            digest = sess.agent.save(buf, domain="pendulum")
            st.finish_session("S", sess.t, sess.finished, digest, agent=buf.getvalue())
    return path


def _edit_session(path, **fields):
    with sqlite3.connect(path) as con:
        for k, v in fields.items():
            con.execute(f"UPDATE sessions SET {k} = ?", (v,))


# ------------------------------------------------------------ 1. data never runs code


def test_a_domain_named_by_a_file_or_store_is_never_imported_or_called(tmp_path):
    # one process runs every case (any import of os:abort would kill it, signal:pause hang it)
    marks = tmp_path / "marks"
    marks.mkdir()
    mod = tmp_path / "mod"
    mod.mkdir()
    (mod / "marker_mod.py").write_text(textwrap.dedent(f"""
        import pathlib
        pathlib.Path({str(marks / 'imported')!r}).write_text('x')
        def preset():
            pathlib.Path({str(marks / 'called')!r}).write_text('x')
    """))
    good = _pendulum_agent(tmp_path)
    store = _session_store(tmp_path)
    cases = []
    for i, name in enumerate(HOSTILE + ["marker_mod:preset"]):
        npz = _npz_with(tmp_path / f"h{i}.npz", good, meta={"domain": name})
        cases += [["evaluate", str(npz), "--episodes", "1"], ["watch", str(npz), "--gif", str(tmp_path / "w.gif")]]
        st = tmp_path / f"h{i}.sqlite"
        st.write_bytes(store.read_bytes())
        cfg = {"domain": name, "agent": "ktd-fb", "rho_tp": 1.0, "rho_tn": 1.0, "seed": 3, "window": 0}
        _edit_session(st, config=json.dumps(cfg))
        cases += [["replay", "S", "--store", str(st)], ["evaluate", "S", "--store", str(st)]]
    driver = textwrap.dedent("""
        import contextlib, io, json, sys
        from ktdfb.frontends.cli import main
        out = []
        for argv in json.loads(sys.argv[1]):
            err = io.StringIO()
            with contextlib.redirect_stderr(err):
                try:
                    code = main(argv)
                except SystemExit as e:
                    code = e.code
            out.append([code if isinstance(code, int) else 1, err.getvalue() or str(code)])
        print(json.dumps(out))
    """)
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    env = {**os.environ, "PYTHONPATH": f"{mod}{os.pathsep}{os.environ.get('PYTHONPATH', '')}", "TMPDIR": str(tmpdir)}
    proc = subprocess.run([sys.executable, "-c", driver, json.dumps(cases)], capture_output=True, text=True,
                          env=env, stdin=subprocess.DEVNULL, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = json.loads(proc.stdout.strip().splitlines()[-1])
    for argv, (code, text) in zip(cases, results):
        assert code in (1, 2) and len(text.strip().splitlines()) == 1, (argv, code, text)
        assert "never imported" in text, (argv, text)
    assert not any(marks.iterdir()) and not any(tmpdir.iterdir())


def test_a_users_own_domain_loads_when_named_on_the_command_line(tmp_path, capsys):
    from ktdfb.runs.evaluation import load_trained
    from ktdfb.domains.presets import resolve_preset

    dom = "ktdfb.domains.examples.cartpole:preset"
    a = make_agent("ktd", resolve_preset(dom).features())
    a.save(tmp_path / "c.npz", domain=dom)
    with pytest.raises(SystemExit) as e:
        main(["evaluate", str(tmp_path / "c.npz"), "--episodes", "1"])
    assert "--domain" in _one_line(e, capsys, 2)
    assert main(["evaluate", str(tmp_path / "c.npz"), "--episodes", "1", "--domain", dom]) == 0
    with pytest.raises(ValueError, match="not of --domain"):
        load_trained(_pendulum_agent(tmp_path), domain=dom)


# ------------------------------------------------------------ 2. foreign origins


def _live_server():
    sys.path.insert(0, str(pathlib.Path(__file__).parent))
    from test_live import _runner

    from ktdfb.frontends.live.harness import serving as _server

    return _runner, _server


def test_a_page_of_another_origin_cannot_drive_a_session():
    websockets = pytest.importorskip("websockets.sync.client")
    import http.client

    from websockets.exceptions import ConnectionClosed

    from ktdfb.frontends.live.server import FOREIGN_ORIGIN

    _runner, _server = _live_server()
    runner = _runner()
    with _server(runner) as (url, port):
        ws_url = f"ws://127.0.0.1:{port}/ws?token={runner.token}"
        for origin in ("http://evil.example", "null", f"http://127.0.0.1:{port + 1}"):
            with websockets.connect(ws_url, origin=origin) as ws:
                with pytest.raises(ConnectionClosed) as closed:
                    ws.recv(timeout=5)
            assert closed.value.rcvd.code == FOREIGN_ORIGIN, origin
        assert runner.control == 0 and runner.session.t == 0      # nothing was driven
        for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}"):
            host = origin.removeprefix("http://")
            with websockets.connect(f"ws://{host}/ws?token={runner.token}", origin=origin) as ws:
                ws.send(json.dumps({"type": "pause", "token": runner.token}))
                while (r := json.loads(ws.recv(timeout=10)))["type"] in ("frame", "history"):
                    pass
                assert r["type"] == "ack"
        # every answer carries the security headers; a foreign Host is refused
        for method, path, host, status in [("GET", "/", "evil.example", 403), ("GET", "/nope", None, 404),
                                           ("POST", "/", None, 405), ("GET", "/", None, 200)]:
            con = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
            con.putrequest(method, path, skip_host=True)
            con.putheader("Host", host or f"127.0.0.1:{port}")
            con.endheaders()
            resp = con.getresponse()
            resp.read()
            assert resp.status == status, (method, path, host)
            assert resp.getheader("X-Content-Type-Options") == "nosniff" and resp.getheader("X-Frame-Options") == "DENY"
            assert "connect-src 'self'" in resp.getheader("Content-Security-Policy")
            con.close()


def test_the_message_limit_counts_bytes():
    from ktdfb.frontends.live.server import MAX_MESSAGE, MessageError, parse_message

    text = json.dumps({"type": "pause", "token": "t", "x": "\u00e9" * 300}, ensure_ascii=False)
    assert len(text) <= MAX_MESSAGE < len(text.encode())
    with pytest.raises(MessageError, match="too long"):
        parse_message(text, "t")


# ------------------------------------------------------------ 3. outputs never destroy inputs


def _fingerprint(*paths):
    return [p.read_bytes() for p in paths]


def test_no_output_path_destroys_an_input(tmp_path, capsys):
    store = _session_store(tmp_path, name="s.gif")      # a store whose name is a GIF's
    trials = tmp_path / "t.sqlite"
    with Store(trials) as st:
        run_sweep([TrialConfig.of("pendulum", "ktd", steps=5)], store=st, jobs=1, quiet=True)
    part = tmp_path / "t.csv.part"
    part.write_bytes(trials.read_bytes())         # a store whose name is the export's old temporary name
    (tmp_path / "link.csv").symlink_to(trials)
    os.link(trials, tmp_path / "hard.csv")
    (tmp_path / "r").mkdir()
    exported = tmp_path / "r" / "table2.csv"
    main(["export", "--store", str(trials), "--out", str(exported)])
    capsys.readouterr()
    keep = [store, trials, part, exported]
    before = _fingerprint(*keep)
    for argv in (["watch", "S", "--store", str(store), "--gif", str(store)],
                 ["export", "--store", str(trials), "--out", str(tmp_path / "link.csv")],
                 ["export", "--store", str(trials), "--out", str(tmp_path / "hard.csv")],
                 ["report", "--store", str(exported), "--out", str(tmp_path / "r")],
                 ["reproduce", "table2", "--quick", "--domains", "pendulum", "--out", str(tmp_path / "r"),
                  "--store", str(tmp_path / "r" / "figure2.png")]):
        if argv[0] == "reproduce":
            os.link(trials, tmp_path / "r" / "figure2.png")
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert "would destroy an input" in _one_line(e, capsys, 2), argv
    assert _fingerprint(*keep) == before
    # a store named as the export's temporary file once was is exported and kept
    assert main(["export", "--store", str(part), "--out", str(tmp_path / "t.csv")]) == 0
    assert part.read_bytes() == before[2] and len(read_csv_export(tmp_path / "t.csv")) == 1
    # and an unrelated X.part is left alone
    other = tmp_path / "t.csv.part.keep"
    (tmp_path / "t.csv.part").rename(other)
    (tmp_path / "t.csv.part").write_text("mine")
    assert main(["export", "--store", str(other), "--out", str(tmp_path / "t.csv")]) == 0
    assert (tmp_path / "t.csv.part").read_text() == "mine" and len(read_csv_export(tmp_path / "t.csv")) == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".t.csv.")]


# ------------------------------------------------------------ 4. a full disk


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MB tmpfs at tmp_path/disk (root only; skipped where mounting is not allowed)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True).returncode:
        pytest.skip("mounting a small tmpfs is not allowed here (needs root)")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)


def test_a_full_disk_stops_the_sweep_at_once_and_loses_no_held_trial(small_disk, tmp_path, capsys, monkeypatch):
    import re

    from ktdfb.experiments import backends

    ran = []
    real = backends.run_trial
    monkeypatch.setattr(backends, "run_trial", lambda cfg, **kw: ran.append(cfg.seed) or real(cfg, **kw))
    store = small_disk / "m.sqlite"
    argv = ["run", "pendulum", "ktd", "--steps", "5", "--trials", "300", "--jobs", "1", "--quiet", "--store", str(store)]
    with pytest.raises(SystemExit) as e:
        main(argv)
    text = _one_line(e, capsys, 1)
    held = int(re.search(r"(\d+) finished trial\(s\) are held", text).group(1))
    side = small_disk / "m.sqlite.unsaved.csv"
    with Store(store, readonly=True) as st:
        in_store = len(st.records())
    in_side = len(read_csv_export(side)) if side.exists() else 0
    assert held == in_store + in_side and 50 < held < 300
    assert len(ran) <= held + 1          # nothing computed after the disk was known full
    assert "--spill" in text
    # with a spill folder on another file system every trial is held; the resumed sweep
    # computes only what was not held
    spill = tmp_path / "spill"
    spill.mkdir()
    ran.clear()
    with pytest.raises(SystemExit) as e:
        main(argv + ["--spill", str(spill)])
    _one_line(e, capsys, 1)
    assert len(ran) == 300 - in_store
    spilled = read_csv_export(spill / "m.sqlite.unsaved.csv")
    with Store(store, readonly=True) as st:
        assert len(st.records()) + len(spilled) >= 300 and {r["config"]["seed"] for r in spilled} | \
            {r["config"]["seed"] for r in st.records()} == set(range(300))
    ran.clear()
    main(argv + ["--spill", str(spill)])                 # resumed: nothing is computed again
    assert ran == []


def test_a_store_that_cannot_be_opened_leaves_no_wal_or_shm(small_disk, tmp_path, capsys):
    store = tmp_path / "m.sqlite"
    with Store(store) as st:
        run_sweep([TrialConfig.of("pendulum", "ktd", steps=5)], store=st, jobs=1, quiet=True)
    on_disk = small_disk / "m.sqlite"
    on_disk.write_bytes(store.read_bytes())
    try:                                                # the disk full to the last byte
        with open(small_disk / "fill", "wb") as f:
            while True:
                f.write(b"\0" * 4096)
                f.flush()
    except OSError:
        pass
    with pytest.raises(SystemExit) as e:
        main(["run", "pendulum", "ktd", "--steps", "5", "--trials", "2", "--jobs", "1", "--quiet",
              "--store", str(on_disk)])
    _one_line(e, capsys, 1)
    assert sorted(p.name for p in small_disk.iterdir()) == ["fill", "m.sqlite"]
    assert main(["export", "--store", str(on_disk), "--out", str(tmp_path / "e.csv")]) == 0


# ------------------------------------------------------------ 5. bounded resources


@pytest.mark.parametrize("argv", [
    ["run", "pendulum", "ktd", "--trials", str(10**9)],
    ["run", "pendulum", "ktd", "--jobs", str(10**6)],
    ["run", "pendulum", "ktd", "--steps", str(10**26)],
    ["live", "pendulum", "--max-steps", str(10**26)],
    ["evaluate", "x.npz", "--episodes", str(10**9)],
    ["evaluate", "x.npz", "--max-steps", str(10**9)],
    ["watch", "x.npz", "--gif", "x.gif", "--steps", str(10**7)],
])
def test_sizes_past_their_documented_limits_are_refused_before_anything_runs(argv, capsys, tmp_path,
                                                                             monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert "at most" in _one_line(e, capsys, 2) and not any(tmp_path.iterdir())


def _limited(code: str, tmp_path, gib=6):
    """Run ``code`` in a process whose address space is capped (an allocation past it is a
    MemoryError, not a machine out of memory)."""
    import resource

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (gib * 2**30, gib * 2**30))

    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, preexec_fn=cap,
                          cwd=tmp_path, timeout=300, stdin=subprocess.DEVNULL)


def test_an_agent_file_is_checked_before_anything_it_describes_is_allocated(tmp_path):
    good = _pendulum_agent(tmp_path)
    d = 10**5        # a 47 KB file that says dim 100 000: an 80 GB Sigma
    _npz_with(tmp_path / "dim.npz", good, meta={"dim": d})
    # a bomb: a Sigma whose header says (50 000, 50 000) and whose zeros deflate to little
    with zipfile.ZipFile(tmp_path / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as z:
        with zipfile.ZipFile(good) as g:
            z.writestr("meta.npy", g.read("meta.npy"))
            z.writestr("mu.npy", g.read("mu.npy"))
        with z.open("Sigma.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "<f8", "fortran_order": False,
                                                    "shape": (50_000, 50_000)})
            block = bytes(2**24)
            for _ in range(2**29 // 2**24):      # 512 MB of zeros, ~0.5 MB deflated
                f.write(block)
    for name, match in (("dim.npz", "dimension 100000"), ("bomb.npz", "shape")):
        proc = _limited(f"from ktdfb.frontends.cli import main; main(['evaluate', {name!r}, '--episodes', '1'])", tmp_path)
        err = proc.stderr.strip()
        assert proc.returncode == 2 and len(err.splitlines()) == 1 and match in err, err[-1500:]


@pytest.mark.parametrize("change,match", [
    ({"arrays": {"extra": np.zeros(3)}}, "does not save"),
    ({"meta": [1, 2]}, "not a JSON object"),
    ({"arrays": {"Sigma_tril": np.zeros(6)}}, "shape"),
    ({"arrays": {"mu": np.full(75, np.nan)}}, "not finite"),
    ({"meta": {"agent": "dqn"}}, "unknown agent"),
    ({"meta": {"config": {"gamma": "0.9"}}}, "gamma"),
    ({"meta": {"t": -1}}, "t must be >= 0"),
    ({"meta": {"n_actions": 2}}, "2 actions"),
    ({"drop": ["Sigma_tril"]}, "lacks the array 'Sigma_tril'"),
    ({"arrays": {"Sigma": np.eye(75)}, "drop": ["Sigma_tril"]}, None),     # a file of before: still read
])
def test_a_hostile_agent_file_is_one_line(tmp_path, capsys, change, match):
    bad = _npz_with(tmp_path / "bad.npz", _pendulum_agent(tmp_path), **change)
    if match is None:
        assert main(["evaluate", str(bad), "--episodes", "1"]) == 0
        return
    with pytest.raises(SystemExit) as e:
        main(["evaluate", str(bad), "--episodes", "1"])
    assert match in _one_line(e, capsys, 2)


_WATCH_PEAK = """
import resource, sys
from ktdfb.agents import make_agent
from ktdfb.domains.presets import PRESETS
from ktdfb.runs.evaluation import watch
n = watch(make_agent("ktd", PRESETS["pendulum"].features()), "pendulum", sys.argv[1], steps=int(sys.argv[2]))
print(n, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * (1 if sys.platform == "darwin" else 1024))
"""


def test_watch_streams_its_frames_and_writes_each_one(tmp_path):
    # the peak memory of a fresh process (every allocation, Pillow's images included) for
    # 100 and for 1000 frames: 900 more frames may add at most a tenth of a frame each (a
    # 300 x 240 RGB frame is 216 KB; holding them would add 194 MB, their GIF palettes 65 MB)
    pytest.importorskip("PIL")
    from PIL import Image

    peaks = []
    for steps in (100, 1000):
        gif = tmp_path / f"w{steps}.gif"
        out = subprocess.run([sys.executable, "-c", _WATCH_PEAK, str(gif), str(steps)], capture_output=True,
                             text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        n, peak = map(int, out.stdout.split())
        assert n == steps and Image.open(gif).n_frames == steps
        peaks.append(peak)
    frame = 300 * 240 * 3
    assert peaks[1] - peaks[0] < 900 * frame / 10, peaks


def test_report_curves_hold_memory_per_cell_not_per_trial(tmp_path):
    from ktdfb.experiments.analysis import curve_stats

    rng = np.random.default_rng(1)
    recs = [{"episode_ends": np.sort(rng.choice(np.arange(1, 5001), 40, replace=False)).tolist()}
            for _ in range(2000)]
    tracemalloc.start()
    curve_stats(recs, 5000)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 2_000_000, peak        # trials x horizon would be 2000 x 5000 x 8 = 80 MB


def test_dropping_grid_points_allocates_no_second_grid():
    from ktdfb.maths.posterior import PosteriorGrid

    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 4, 4))
    g = PosteriorGrid(rng.standard_normal((6, 4)), A @ np.swapaxes(A, 1, 2))
    before, want = g.Ls, g.Ls[[0, 2, 5]].copy()
    g.keep(np.array([0, 2, 5]))
    assert np.shares_memory(g.Ls, before) and np.array_equal(g.Ls, want) and g.Ls.flags.c_contiguous


# ------------------------------------------------------------ 6. hostile stores


def _trials_store(tmp_path):
    path = tmp_path / "t.sqlite"
    with Store(path) as st:
        run_sweep([TrialConfig.of("pendulum", "ktd", steps=300, seed=s) for s in range(2)], store=st, jobs=1,
                  quiet=True)
    return path


@pytest.mark.parametrize("column,value,match", [
    ("episode_ends", "[3, 1", "episode_ends must be a JSON list"),     # bytes flipped inside JSON
    ("episode_ends", "[[1]]", "episode_ends must be a JSON list"),
    ("restarts", '{"a": 1}', "restarts must be a JSON list"),
    ("rho_tp", 5.0, "rho_tp must be in [0, 1]"),
    ("agent", "bogus", "agent must be one of"),
    ("steps", "3x0", "steps must be an integer"),     # text in an INTEGER column
    ("counts", "nonsense", "counts must be"),
    ("version", "<script>alert(1)</script>", "version must be"),
    ("domain", "os:abort", "key does not name"),
])
def test_a_hostile_store_row_is_one_line_in_every_command(tmp_path, capsys, column, value, match):
    path = _trials_store(tmp_path)
    with sqlite3.connect(path) as con:
        con.execute(f"UPDATE trials SET {column} = ? WHERE seed = 0", (value,))
    for argv in (["report", "--store", str(path), "--out", str(tmp_path / "rep")],
                 ["export", "--store", str(path), "--out", str(tmp_path / "e.csv")],
                 ["run", "pendulum", "ktd", "--steps", "300", "--trials", "2", "--jobs", "1", "--quiet",
                  "--store", str(path)]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert match in _one_line(e, capsys, 1), argv
    assert not (tmp_path / "rep").exists() and not (tmp_path / "e.csv").exists()


@pytest.mark.parametrize("column,value,match", [
    ("counts", "nonsense", "counts must be"),
    ("steps", str(10**30), "steps must be at most"),
    ("version", "<script>", "version must be"),
])
def test_a_hostile_csv_row_is_refused(tmp_path, column, value, match):
    import csv

    out = tmp_path / "good.csv"
    main(["export", "--store", str(_trials_store(tmp_path)), "--out", str(out)])
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    rows[1][rows[0].index(column)] = value
    if column == "steps":       # the key names the row's steps, as a writer would have made it
        key = json.loads(rows[1][rows[0].index("key")]) | {"steps": int(value)}
        rows[1][rows[0].index("key")] = json.dumps(key, sort_keys=True)
    with open(tmp_path / "bad.csv", "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with pytest.raises(StoreError, match=match):
        read_csv_export(tmp_path / "bad.csv")


@pytest.mark.parametrize("config,match", [
    ({"extra": 1}, "unknown"),
    ({"rho_tp": "0.9"}, "rho_tp must be a number"),
    ({"rho_tn": "9" * 10**6}, "rho_tn must be a number"),      # a huge value: a short message
    ({"window": -1}, "window must be a non-negative integer"),
    ({"agent": ["ktd"]}, "agent must be one of"),
])
def test_a_hostile_session_configuration_is_one_line(tmp_path, capsys, config, match):
    path = _session_store(tmp_path)
    cfg = {"domain": "pendulum", "agent": "ktd-fb", "rho_tp": 1.0, "rho_tn": 1.0, "seed": 3, "window": 0} | config
    _edit_session(path, config=json.dumps(cfg))
    for argv in (["replay", "S", "--store", str(path)], ["evaluate", "S", "--store", str(path)]):
        with pytest.raises(SystemExit) as e:
            main(argv)
        line = _one_line(e, capsys, 2 if argv[0] == "evaluate" else 1)
        assert match in line and len(line) < 500, argv


def test_a_damaged_session_row_is_one_line(tmp_path, capsys):
    path = _session_store(tmp_path)
    _edit_session(path, config='{"domain": "pendulum", "agent"')       # bytes flipped in its JSON
    with pytest.raises(SystemExit) as e:
        main(["replay", "S", "--store", str(path)])
    assert "is not a logged session" in _one_line(e, capsys, 1)
    path = _session_store(tmp_path, name="b.sqlite")
    _edit_session(path, final=b"PK\x03\x04 not a zip")
    with pytest.raises(SystemExit) as e:
        main(["replay", "S", "--store", str(path)])
    assert "final posterior" in _one_line(e, capsys, 1)


def _listener(mode):
    """A TCP service that is not a Dask scheduler: it sends garbage, or never answers."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns = []

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            conns.append(c)
            if mode == "garbage":
                c.sendall(b"\xff" * 64 + b"HTTP/1.1 200 OK\r\n\r\n" * 8)

    threading.Thread(target=serve, daemon=True).start()
    return srv, srv.getsockname()[1]


@pytest.mark.parametrize("mode", ["garbage", "silent"])
def test_an_address_that_is_not_a_scheduler_fails_within_its_timeout(tmp_path, capsys, monkeypatch, mode):
    pytest.importorskip("dask.distributed")
    from ktdfb.frontends import cli

    monkeypatch.setattr(cli, "CONNECT_TIMEOUT_S", 2)
    srv, port = _listener(mode)
    t0 = time.monotonic()
    try:
        with pytest.raises(SystemExit) as e:
            main(["run", "pendulum", "ktd", "--steps", "5", "--trials", "1", "--quiet", "--address",
                  f"tcp://127.0.0.1:{port}", "--store", str(tmp_path / "s.sqlite")])
    finally:
        srv.close()
    assert time.monotonic() - t0 < 2 + 5 + 5
    assert "not a Dask scheduler" in _one_line(e, capsys, 1) and not (tmp_path / "s.sqlite").exists()


def test_sigterm_ends_any_command_in_one_line(tmp_path):
    pytest.importorskip("dask.distributed")
    srv, port = _listener("silent")
    agent = _pendulum_agent(tmp_path)
    try:
        for argv in (["run", "pendulum", "ktd", "--steps", "5", "--trials", "1", "--quiet", "--address",
                      f"tcp://127.0.0.1:{port}"],
                     ["evaluate", str(agent), "--episodes", "100000"]):
            proc = subprocess.Popen(CLI + argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    stdin=subprocess.DEVNULL)
            time.sleep(6)          # past the imports, inside the connect or the replay
            assert proc.poll() is None, proc.communicate()
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=60)
            assert proc.returncode == 130 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    finally:
        srv.close()


# ------------------------------------------------------------ 7. smaller items


def test_ktd_update_refuses_to_return_an_infinite_posterior():
    from ktdfb.maths.ktd import ktd_update

    with pytest.raises(FloatingPointError, match="overflowed"):
        ktd_update(np.zeros(3), 1e308 * np.eye(3), np.ones(3), 1.0, 0.5)


def test_replay_of_an_unfinished_session_replays_up_to_its_last_logged_step(tmp_path, capsys):
    path = _session_store(tmp_path, steps=40, finish=False)
    assert main(["replay", "S", "--store", str(path)]) == 0
    out = capsys.readouterr().out
    assert "did not finish" in out and "replayed its 40 steps" in out
