"""The tools as people use them: the command line's conventions, progress, trained agents
(save, watch, evaluate), a user's own Gymnasium task, the rgb_array frames, the API
reference."""

from __future__ import annotations

import argparse
import io
import json
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest

from ktdfb.frontends.cli import _parser, main
from ktdfb.runs.evaluation import evaluate, load_trained
from ktdfb.experiments.backends import Progress, run_sweep
from ktdfb.experiments.runner import TrialConfig, run_trial
from ktdfb.experiments.store import Store
from ktdfb.agents import AGENTS
from ktdfb.domains.presets import PRESETS, resolve_preset

ROOT = pathlib.Path(__file__).resolve().parents[1]
CARTPOLE = "ktdfb.domains.examples.cartpole:preset"


# ------------------------------------------------------------ command-line conventions


def test_version_and_every_option_has_help_and_every_command_an_example(capsys):
    from ktdfb._version import __version__

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"ktdfb {__version__}"
    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) >= {"run", "reproduce", "live", "report", "export", "replay", "watch", "evaluate"}
    for name, cmd in sub.choices.items():
        assert cmd.epilog and cmd.epilog.startswith("examples:") and f"ktdfb {name}" in cmd.epilog, name
        for action in cmd._actions:
            assert action.help, f"ktdfb {name} {action.option_strings or action.dest} has no help text"


def test_the_package_is_typed_and_licensed():
    import tomllib

    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["license"] == "MIT" and (ROOT / "LICENSE").is_file()
    assert any(c.startswith("Programming Language :: Python :: 3.11") for c in meta["classifiers"])
    assert meta["urls"] and (ROOT / "src" / "ktdfb" / "py.typed").is_file()


def test_the_first_run_estimate_is_the_slowest_pair_measured():
    from ktdfb.runs.warmup import FIRST_RUN_S, first_run_estimate

    assert set(FIRST_RUN_S) == set(PRESETS) and all(set(row) == set(AGENTS) for row in FIRST_RUN_S.values())
    assert first_run_estimate([]) == 0
    assert first_run_estimate([("pendulum", "ktd")]) == FIRST_RUN_S["pendulum"]["ktd"]
    both = [("pendulum", "ktd"), ("octopus", "ktd-fb")]
    assert first_run_estimate(both) == max(FIRST_RUN_S["pendulum"]["ktd"], FIRST_RUN_S["octopus"]["ktd-fb"])
    # a user's own domain counts as the agent's slowest built-in one
    assert first_run_estimate([("my-domain", "bql-ps")]) == max(row["bql-ps"] for row in FIRST_RUN_S.values())


def test_compile_fills_the_cache_for_each_pair_asked(monkeypatch, capsys):
    import ktdfb.runs.warmup

    assert main(["compile", "--domains", "pendulum", "--agents", "ktd"]) == 0     # the real work
    assert "[1/1] pendulum ktd (up to about" in capsys.readouterr().out
    done = []
    monkeypatch.setattr(ktdfb.runs.warmup, "compile_once", lambda d, a: done.append((d, a)))
    assert main(["compile", "--domains", "acrobot", "pendulum", "acrobot", "--agents", "bql-ps", "ktd"]) == 0
    assert done == [("acrobot", "bql-ps"), ("acrobot", "ktd"), ("pendulum", "bql-ps"), ("pendulum", "ktd")]
    out = capsys.readouterr().out
    assert "[4/4] pendulum ktd (up to about" in out and "ktdfb compile: done in" in out
    main(["compile"])
    assert len(done) == 4 + len(PRESETS) * len(AGENTS)          # default: every built-in domain and agent
    with pytest.raises(SystemExit) as e:
        main(["compile", "--agents", "ktd-nope"])
    assert e.value.code == 2 and "ktd-nope" in capsys.readouterr().err


_COMPILED_NAMES = """
import json, sys
from numba.core import event
from ktdfb.experiments.runner import TrialConfig, run_trial

names = set()

class Listener(event.Listener):
    def on_start(self, ev):
        d = ev.data.get("dispatcher")
        names.add(f"{getattr(d.py_func, '__module__', '')}.{d.py_func.__qualname__}")

    def on_end(self, ev):
        pass

event.register("numba:compile", Listener())
run_trial(TrialConfig.of(sys.argv[1], sys.argv[2], seed=0, steps=5))
print(json.dumps(sorted(names)))
"""


@pytest.mark.slow
def test_a_first_run_compiles_no_string_formatting(tmp_path):
    """A first feedback trial, on an empty cache, compiles no string machinery: an array
    assigned to a slice inside a kernel compiles numba's shape-mismatch message (unicode
    joins and integer formatting, a fifth of a cold pendulum KTD+FB trial's compiling) into
    every kernel that holds one; the kernels copy with ``copy_vector``/``copy_matrix``.
    Slow: it compiles for about half a minute."""
    import ktdfb

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
           "PYTHONPATH": str(pathlib.Path(ktdfb.__file__).resolve().parents[1])}
    names = json.loads(subprocess.run([sys.executable, "-c", _COMPILED_NAMES, "pendulum", "ktd-fb"], env=env,
                                      capture_output=True, text=True, check=True, timeout=600).stdout)
    assert any("fused_feedback" in n for n in names), names          # it compiled the feedback kernel
    strings = [n for n in names if "unicode" in n or "raise_with_shape_context" in n or "str_generic" in n]
    assert not strings, strings


def test_a_first_run_says_it_is_compiling(monkeypatch, capsys):
    import ktdfb.runs.warmup

    monkeypatch.setattr(ktdfb.runs.warmup, "kernels_cached", lambda: False)
    main(["run", "pendulum", "ktd", "--steps", "20", "--trials", "1", "--jobs", "1", "--quiet"])
    assert "compiling kernels (first run only" not in capsys.readouterr().err    # --quiet says nothing
    main(["run", "pendulum", "ktd", "--steps", "20", "--trials", "1", "--jobs", "1"])
    err = capsys.readouterr().err
    assert "compiling kernels (first run only" in err
    assert f"about {ktdfb.runs.warmup.FIRST_RUN_S['pendulum']['ktd']} s on 2 cores" in err   # this run's pair
    monkeypatch.undo()
    assert ktdfb.runs.warmup.kernels_cached()      # this suite has compiled them by now


# ------------------------------------------------------------ progress


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_is_a_bar_on_a_terminal_and_plain_lines_elsewhere(monkeypatch):
    todo = [TrialConfig.of("pendulum", "ktd", seed=s, steps=100) for s in range(2)]
    plain = io.StringIO()
    pr = Progress(todo, file=plain)
    pr.advance(todo[0].key, 50)             # inside a trial: no line before a minute has passed
    assert plain.getvalue() == ""
    monkeypatch.setattr(Progress, "PLAIN_EVERY_S", 0.0)
    pr.advance(todo[0].key, 60)
    pr.trial_done(todo[0])
    pr.trial_done(todo[1])
    lines = plain.getvalue().splitlines()
    assert "\r" not in plain.getvalue() and lines[-1].startswith("ktdfb: trials 2/2 finished, steps 200/200 (100%)")
    assert "steps 60/200" in lines[0]
    tty = _Tty()
    pr = Progress(todo, file=tty)
    pr.advance(todo[0].key, 30)
    pr.trial_done(todo[0])
    pr.close()
    assert "trials 1/2:  50%" in tty.getvalue() and ": :" not in tty.getvalue() and "\r" in tty.getvalue()
    assert "steps [00:00, eta " in tty.getvalue()      # the bar's time left is the sweep's own estimate


def test_a_trial_reports_its_steps_and_the_record_is_unchanged():
    cfg = TrialConfig.of("pendulum", "ktd-fb", seed=1, steps=250)
    seen = []
    rec = run_trial(cfg, progress=seen.append)
    assert seen == list(range(2, 251, 2)) and rec["episode_ends"] == run_trial(cfg)["episode_ends"]


def test_a_pool_sweep_reports_steps_from_inside_its_trials(monkeypatch):
    todo = [TrialConfig.of("pendulum", "ktd", seed=s, steps=400) for s in range(2)]
    calls = []
    monkeypatch.setattr(Progress, "advance", lambda self, key, n: calls.append((key, n)))
    out = run_sweep(todo, jobs=2, quiet=True)
    assert len(out) == 2 and {k for k, _ in calls} == {c.key for c in todo}
    assert any(n < 400 for _, n in calls)        # reports arrived from inside the trials


# ------------------------------------------------------------ trained agents


def test_trials_that_differ_in_budget_rule_or_variant_save_to_different_files():
    from ktdfb.runs.evaluation import agent_file_name

    base = ("acrobot", "ktd-fb", 1.0, 1.0, 3, 2000)
    names = [agent_file_name(*base), agent_file_name(*base, label_budget=0.1, query="active"),
             agent_file_name(*base, label_budget=0.1, query="random"),
             agent_file_name(*base, label_budget=0.2, query="active"),
             agent_file_name(*base, variant="start at rest"), agent_file_name(*base, variant="start at rest (v2)")]
    assert len(set(names)) == len(names) and names[0] == "acrobot_ktd-fb_rho1.0-1.0_seed3_2000.npz"
    assert all("/" not in n and " " not in n for n in names)


def test_run_saves_agents_that_evaluate_and_watch_read(tmp_path, capsys):
    pytest.importorskip("PIL")
    agents = tmp_path / "agents"
    main(["run", "pendulum", "ktd-fb", "--steps", "300", "--trials", "2", "--jobs", "1", "--quiet",
          "--save-agents", str(agents)])
    files = sorted(agents.glob("*.npz"))
    assert [f.name for f in files] == [f"pendulum_ktd-fb_rho1.0-1.0_seed{s}_300.npz" for s in (0, 1)]
    agent, domain = load_trained(files[0])
    assert domain == "pendulum" and agent.name == "ktd-fb" and agent.t == 300
    capsys.readouterr()
    assert main(["evaluate", str(files[0]), "--episodes", "3", "--max-steps", "200", "--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    got = json.loads(out[-1])
    again = evaluate(agent, "pendulum", episodes=3, max_steps=200)
    assert got["lengths"] == list(again.lengths) and "greedy episodes" in out[0]
    gif = tmp_path / "p.gif"
    assert main(["watch", str(files[0]), "--gif", str(gif), "--steps", "25"]) == 0
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 25 and im.size == (300, 240)
    for argv, match in [(["evaluate", str(tmp_path / "none.npz")], "no saved agent"),
                        (["watch", str(files[0]), "--gif", str(tmp_path / "x.png")], "must end in .gif"),
                        (["evaluate", "s1", "--store", str(tmp_path / "none.sqlite")], "no such file")]:
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and match in capsys.readouterr().err


def test_greedy_evaluation_is_seeded_and_leaves_the_agent_as_it_was():
    from ktdfb.runs.session import Session, SessionConfig

    sess = Session(SessionConfig("mountain-car", "ktd", seed=0))
    for _ in range(300):
        sess.step()
    before = {k: v.copy() for k, v in sess.agent._arrays().items()}
    a = evaluate(sess.agent, "mountain-car", episodes=3, seed=5, max_steps=150)
    b = evaluate(sess.agent, "mountain-car", episodes=3, seed=5, max_steps=150)
    assert a == b and all(np.array_equal(before[k], v) for k, v in sess.agent._arrays().items())
    assert all(1 <= n <= 150 for n in a.lengths) and len(a.finished) == 3
    with pytest.raises(ValueError, match="episodes must be a positive integer"):
        evaluate(sess.agent, "mountain-car", episodes=0)


def test_a_live_session_stores_its_agent_for_watch_and_evaluate(tmp_path, capsys):
    pytest.importorskip("starlette")
    from ktdfb.frontends.live.server import LiveRunner
    from ktdfb.runs.session import SessionConfig

    path = tmp_path / "live.sqlite"
    with Store(path) as store:
        runner = LiveRunner(SessionConfig("acrobot", "ktd-fb", seed=0, window=2), store=store, session_id="s1")
        for _ in range(30):
            runner.advance()
        runner.finish()
    with Store(path, readonly=True) as store:
        agent, domain = load_trained("s1", store=store)
    assert domain == "acrobot" and agent.t == 30
    assert np.array_equal(agent.mu, runner.session.agent.mu)
    assert main(["evaluate", "s1", "--store", str(path), "--episodes", "2", "--max-steps", "50"]) == 0
    assert "acrobot: 2 greedy episodes" in capsys.readouterr().out


# ------------------------------------------------------------ a user's Gymnasium task


def test_a_users_gymnasium_task_runs_through_the_api_run_and_live(tmp_path, capsys):
    preset = resolve_preset(CARTPOLE)
    assert preset.env_id == "CartPole-v1" and CARTPOLE not in PRESETS
    rec_fb = run_trial(TrialConfig.of(CARTPOLE, "ktd-fb", seed=0, steps=1500))
    rec_ktd = run_trial(TrialConfig.of(CARTPOLE, "ktd", seed=0, steps=1500))
    # the trainer's lean rule teaches KTD+FB to balance; the time limit restarts, uncounted
    assert rec_fb["finished"] < rec_ktd["finished"] and rec_fb["restarts"][:2] == [500, 1000]
    assert main(["run", CARTPOLE, "ktd-fb", "--steps", "200", "--trials", "2", "--jobs", "2", "--quiet",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["per_trial"] is not None
    pytest.importorskip("starlette")
    from ktdfb.frontends.live.server import LiveRunner
    from ktdfb.runs.session import SessionConfig

    runner = LiveRunner(SessionConfig(CARTPOLE, "ktd-fb-unknown", seed=0, window=3), token="t")
    frame = runner.advance()
    assert frame["domain"] == CARTPOLE and len(frame["state"]) == 4 and frame["action_name"] in ("push left", "push right")


@pytest.mark.parametrize("domain,match", [
    ("nosuchmodule:preset", "cannot import nosuchmodule"),
    ("ktdfb.domains.examples.cartpole:nothing", "has no nothing"),
    ("ktdfb.domains.examples.cartpole:lean_policy", "is not a DomainPreset"),
    ("cartpole", "invalid choice"),
])
def test_a_bad_user_domain_is_a_one_line_error(capsys, domain, match):
    with pytest.raises(SystemExit) as e:
        main(["run", domain, "ktd"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and match in err and len(err.strip().splitlines()) == 1


def test_a_user_domain_without_a_trainer_policy_says_so():
    import dataclasses

    from ktdfb.domains.references import reference_policy

    bare = dataclasses.replace(resolve_preset(CARTPOLE), trainer_policy=None)
    sys.modules[__name__].bare_preset = bare
    with pytest.raises(ValueError, match="has no trainer_policy"):
        reference_policy(f"{__name__}:bare_preset")


# ------------------------------------------------------------ frames and the API reference


@pytest.mark.parametrize("domain", list(PRESETS))
def test_rgb_array_frames_are_drawn_by_pillow(domain):
    pytest.importorskip("PIL")
    import gymnasium as gym

    p = PRESETS[domain]
    env = gym.make(p.env_id, render_mode="rgb_array", **p.env_kwargs)
    env.reset(seed=0)
    a = env.render()
    env.step(env.action_space.sample())
    b = env.render()
    assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3
    assert (a != a[0, 0]).any() and not np.array_equal(a, b)     # something is drawn, and it moves


def test_the_api_reference_builds_without_warnings(tmp_path):
    pytest.importorskip("pdoc")
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "build_api.py"), str(tmp_path / "api")],
                       capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONWARNINGS": ""})
    assert r.returncode == 0, r.stderr
    pages = {p.relative_to(tmp_path / "api").as_posix() for p in (tmp_path / "api").rglob("*.html")}
    assert {"ktdfb.html", "ktdfb/maths/tmvn.html", "ktdfb/agents.html", "ktdfb/runs/evaluation.html"} <= pages
    assert "truncated_moments" in (tmp_path / "api" / "ktdfb" / "maths" / "tmvn.html").read_text()


def test_human_render_mode_shows_frames_in_a_window():
    pytest.importorskip("pygame")
    code = """
import gymnasium as gym, ktdfb, pygame
env = gym.make('ktdfb/InvertedPendulum-v0', render_mode='human')
env.reset(seed=0)
for _ in range(3):
    env.step(2)
shown = pygame.surfarray.array3d(pygame.display.get_surface())
print(shown.shape, int((shown != 255).any(axis=2).sum()))
env.close()
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"})
    assert r.returncode == 0, r.stderr
    shape, inked = r.stdout.split(")")
    assert shape.strip() == "(300, 240, 3" and int(inked) > 500


def _live_command(tmp_path, *options):
    """``ktdfb live pendulum`` on a free port with a store in tmp_path: (process, port, store)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    store = tmp_path / "live.sqlite"
    proc = subprocess.Popen([sys.executable, "-m", "ktdfb.frontends.cli", "live", "pendulum", "--port", str(port), *options,
                             "--store", str(store)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, port, store


def test_ktdfb_live_end_to_end_saves_the_agent(tmp_path):
    """The command itself: bind, print the address, step while a page is connected, end at
    --max-steps, store the session with its agent (then evaluate reads it)."""
    pytest.importorskip("uvicorn")
    websockets = pytest.importorskip("websockets.sync.client")
    import re

    proc, port, store = _live_command(tmp_path, "--max-steps", "15", "--steps-per-second", "30", "--window", "2")
    try:
        line = proc.stdout.readline()
        token = re.search(r"open http://127\.0\.0\.1:\d+/\?token=(\S+)", line).group(1)
        frames = 0
        with websockets.connect(f"ws://127.0.0.1:{port}/ws?token={token}") as ws:
            while (m := json.loads(ws.recv(timeout=60)))["type"] != "ended":
                frames += m["type"] == "frame"
        assert "step limit" in m["why"] and any(c.startswith("ktdfb evaluate") for c in m["commands"])
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 0 and frames == 15, err
    with Store(store, readonly=True) as st:
        (sid,) = st.session_ids()
        rec = st.session(sid)
    assert rec["steps"] == 15 and rec["agent"] is not None and f"ktdfb replay {sid} --store" in out
    assert "ended (the step limit" in out and "Traceback" not in err
    with Store(store, readonly=True) as st:
        agent, domain = load_trained(sid, store=st)
    assert domain == "pendulum" and agent.t == 15


@pytest.mark.parametrize("sig,why", [(signal.SIGTERM, "SIGTERM"), (signal.SIGINT, "Ctrl-C")])
def test_a_signal_ends_a_live_session_saved_and_said_without_a_traceback(tmp_path, sig, why):
    pytest.importorskip("uvicorn")
    websockets = pytest.importorskip("websockets.sync.client")
    import re

    proc, port, store = _live_command(tmp_path, "--steps-per-second", "30")
    try:
        token = re.search(r"token=(\S+)", proc.stdout.readline()).group(1)
        with websockets.connect(f"ws://127.0.0.1:{port}/ws?token={token}") as ws:
            while json.loads(ws.recv(timeout=60)).get("step", 0) < 10:
                pass
            proc.send_signal(sig)
            while (m := json.loads(ws.recv(timeout=60)))["type"] != "ended":
                pass
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert m["why"] == why and len(m["commands"]) == 3
    assert proc.returncode == 0 and "Traceback" not in err and f"ended ({why})" in out, (out, err)
    with Store(store, readonly=True) as st:
        (sid,) = st.session_ids()
        assert st.session(sid)["steps"] == m["t"] >= 10


def _timed_warm(path):
    import time as _t

    def warm(domain, agent):
        start = _t.time()
        _t.sleep(0.4)
        with open(path, "a") as f:
            f.write(f"{start} {_t.time()}\n")
    return warm


def _compile_in_process(path, cache):
    import os as _os

    _os.environ["NUMBA_CACHE_DIR"] = cache
    from ktdfb.runs import warmup as _compile

    warm = _timed_warm(path)
    _compile.compile_once("pendulum", "ktd-fb", warm=warm)
    _compile.compile_once("pendulum", "ktd-fb", warm=warm)     # once per process and pair


def test_the_workers_of_a_machine_compile_one_at_a_time(tmp_path):
    import multiprocessing as mp

    log = tmp_path / "warm.log"
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_compile_in_process, args=(str(log), str(tmp_path / "cache"))) for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    spans = sorted(tuple(map(float, line.split())) for line in log.read_text().splitlines())
    assert len(spans) == 3 and all(p.exitcode == 0 for p in procs)
    assert all(b_start >= a_end for (_, a_end), (b_start, _) in zip(spans, spans[1:]))   # never two at once
