"""The live trainer (issue 7): the label rule, message validation, the store, replay,
and a real headless Chromium driving the page with the keyboard."""

from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest

from ktdfb.domains.envs import pendulum_heuristic
from ktdfb.experiments.store import Store
from ktdfb.maths.feedback import feedback_update
from ktdfb.maths.ktd import ktd_update
from ktdfb.runs.session import LabelRefused, Session, SessionConfig, replay_session
from ktdfb.domains.trainers import SimulatedTrainer

pytest.importorskip("starlette", reason="the live trainer needs the 'live' extra: pip install 'ktdfb[live]'")
from ktdfb.frontends.live.harness import drive, serving  # noqa: E402
from ktdfb.frontends.live.server import LiveRunner, parse_message  # noqa: E402


def _pure_replay(cfg: SessionConfig, history):
    """The posterior from the prior by the pure functions ktd_update then feedback_update,
    over the closed steps in order (an oracle independent of the fused agent)."""
    sess = Session(cfg)
    feats, p = sess.agent.features, sess.preset
    mu = np.full(feats.dim, p.agent.prior_mean)
    Sigma = p.agent.prior_var * np.eye(feats.dim)
    for r in history:
        h = feats(r.state)[r.action] - (0.0 if r.terminal else p.agent.gamma * feats(r.next_state)[r.next_action])
        mu, Sigma = ktd_update(mu, Sigma, h, r.reward, p.agent.sigma_r)
        if r.label is not None:
            mu, Sigma, _ = feedback_update(mu, Sigma, feats(r.state), r.action, r.label, cfg.rho_tp, cfg.rho_tn)
    return mu, Sigma


# ------------------------------------------------------------ the label rule


def test_labels_reach_their_own_step_within_the_window_and_are_refused_after():
    cfg = SessionConfig("pendulum", "ktd-fb", 0.9, 0.8, seed=1, window=3)
    sess = Session(cfg)
    closed = []
    sess.on_close = closed.append
    for _ in range(5):
        sess.step()
    assert sess.open_steps == [3, 4, 5] and [r.step for r in closed] == [1, 2]
    sess.label(3, True)
    sess.label(5, False)
    before = sess.posterior_arrays()
    for bad, match in [((2, True), "closed"), ((6, True), "does not exist"), ((3, False), "already labelled"),
                       ((0, True), "does not exist"), (("4", True), "integer"), ((4, 1), "True")]:
        with pytest.raises(LabelRefused, match=match):
            sess.label(*bad)
    after = sess.posterior_arrays()
    assert all(np.array_equal(before[k], after[k]) for k in before)     # refusals change nothing
    sess.step()
    sess.step()
    sess.flush()
    labels = {r.step: r.label for r in closed}
    assert labels == {1: None, 2: None, 3: True, 4: None, 5: False, 6: None, 7: None}
    mu, Sigma = _pure_replay(cfg, closed)
    assert np.abs(sess.agent.mu - mu).max() < 1e-10 and np.abs(sess.agent.Sigma - Sigma).max() < 1e-10


def test_a_trial_is_a_session_with_the_simulated_trainer():
    from ktdfb.experiments.runner import TrialConfig, run_trial

    rec = run_trial(TrialConfig.of("pendulum", "ktd-fb", 1.0, 1.0, seed=4, steps=300))
    sess = Session(SessionConfig("pendulum", "ktd-fb", seed=4))
    trainer = SimulatedTrainer(pendulum_heuristic, 1.0, 1.0, seed=sess.trainer_seed)
    for _ in range(300):
        sess.step(trainer)
    assert sess.episode_ends == rec["episode_ends"]


# ------------------------------------------------------------ messages


def _runner(**kw):
    cfg = SessionConfig("pendulum", kw.pop("agent", "ktd-fb-unknown"), seed=0, window=kw.pop("window", 4))
    return LiveRunner(cfg, token="secret-token", **kw)


@pytest.mark.parametrize("text,match", [
    ("not json", "not JSON"),
    ("[1, 2]", "JSON object"),
    (json.dumps({"type": "label", "step": 1, "good": True}), "token"),
    (json.dumps({"type": "label", "step": 1, "good": True, "token": "wrong"}), "token"),
    (json.dumps({"type": "shutdown", "token": "secret-token"}), "unknown message type"),
    (json.dumps({"type": "label", "step": 1, "good": True, "path": "/etc/passwd", "token": "secret-token"}),
     "unexpected fields"),
    (json.dumps({"type": "label", "step": 1, "token": "secret-token"}), "missing"),
    (json.dumps({"type": "label", "step": "1", "good": True, "token": "secret-token"}), "integer"),
    (json.dumps({"type": "label", "step": 1, "good": 1, "token": "secret-token"}), "true or false"),
    (json.dumps({"type": "speed", "sps": 1e9, "token": "secret-token"}), "speed"),
    (json.dumps({"type": "label", "step": 99, "good": True, "token": "secret-token"}), "does not exist"),
    ("x" * 600, "too long"),
])
def test_malformed_or_out_of_order_messages_are_refused_and_change_nothing(text, match):
    runner = _runner()
    for _ in range(3):
        runner.advance()
    before = runner.session.posterior_arrays()
    reply = runner.handle(text)
    assert reply["type"] == "error" and match in reply["message"]
    assert runner.sps == 5.0 and not runner.paused
    assert all(rec.label is None for rec in runner.session._open)
    after = runner.session.posterior_arrays()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_valid_messages_and_the_frame():
    runner = _runner()
    frame = runner.advance()
    # a few numbers for the page to draw, no picture
    assert frame["step"] == 1 and "image" not in frame and frame["scene"] is None and len(frame["state"]) == 2
    assert frame["domain"] == "pendulum" and "fewer failures are better" in frame["better"]
    assert len(json.dumps(frame)) < 2000
    assert np.array(frame["rho"]).shape == (6, 6) and frame["action_name"] in ("push left", "no push", "push right")
    assert runner.handle(json.dumps({"type": "label", "step": 1, "good": False, "token": "secret-token"})) == \
        {"type": "ack", "step": 1, "label": False, "ignored": False}
    ktd = _runner(agent="ktd")             # a label to an agent that learns from rewards only
    ktd.advance()
    assert ktd.handle(json.dumps({"type": "label", "step": 1, "good": True, "token": "secret-token"}))["ignored"]
    assert runner.handle(json.dumps({"type": "pause", "token": "secret-token"}))["state"]["paused"]
    assert runner.handle(json.dumps({"type": "speed", "sps": 12.5, "token": "secret-token"}))["state"]["sps"] == 12.5
    assert parse_message(json.dumps({"type": "resume", "token": "t", "sent": 1.0}), "t")["type"] == "resume"


@pytest.mark.parametrize("kw,match", [({"max_steps": 0}, "max_steps must be a positive integer or None"),
                                      ({"max_steps": True}, "max_steps"), ({"max_steps": 2.0}, "max_steps"),
                                      ({"steps_per_second": 0.0}, "steps_per_second")])
def test_bad_runner_settings_are_refused_naming_the_argument(kw, match):
    with pytest.raises(ValueError, match=match):
        LiveRunner(SessionConfig("pendulum", "ktd", seed=0), token="t", **kw)


def test_the_octopus_frame_carries_its_arm_for_the_page_to_draw():
    cfg = SessionConfig("octopus", "ktd", seed=0)
    runner = LiveRunner(cfg, token="t")
    frame = runner.advance()
    nodes = np.array(frame["scene"]["nodes"])
    assert nodes.shape == (2 * frame["scene"]["pairs"], 2) and np.isfinite(nodes).all()


# ------------------------------------------------------------ store and replay


def test_store_log_and_bit_for_bit_replay(tmp_path):
    from ktdfb.frontends.cli import main

    path = tmp_path / "live.sqlite"
    with Store(path) as store:
        runner = _runner(store=store, session_id="s1", keep_history=True)
        rng = np.random.default_rng(0)
        for _ in range(120):
            frame = runner.advance()
            if rng.random() < 0.7:     # a label on most steps, some of them late
                step = max(1, frame["step"] - int(rng.integers(0, 4)))
                runner.handle(json.dumps({"type": "label", "step": step, "good": bool(rng.random() < 0.6),
                                          "token": "secret-token"}))
        runner.finish()
        rec = store.session("s1")
    assert rec["steps"] == 120 and rec["config"]["agent"] == "ktd-fb-unknown"
    labelled = [r for r in runner.history if r.label is not None]
    assert len(rec["labels"]) == len(labelled) > 50
    for row, r in zip(rec["label_rows"], labelled):
        assert row["step"] == r.step and row["action"] == r.action and row["label"] == r.label
        assert np.array_equal(row["state"], r.state) and row["closed_wall"] >= row["label_wall"]
    again = replay_session(rec)
    assert rec["final"] is None and again.agent.posterior_digest() == rec["final_digest"]
    assert main(["replay", "s1", "--store", str(path)]) == 0
    with pytest.raises(SystemExit, match="no session 'nope'"):
        main(["replay", "nope", "--store", str(path)])


# ------------------------------------------------------------ a real browser


def _open_page(p, exe, url):
    """A headless Chromium showing the page at ``url`` once its first frame has arrived
    (the harness evaluates scripts, so the page's CSP is bypassed): (browser, page)."""
    browser = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
    page = browser.new_context(bypass_csp=True).new_page()
    page.goto(url)
    page.wait_for_function("window.ktdfb.frame !== null", timeout=15000)
    return browser, page


def _chromium():
    pw = pytest.importorskip("playwright.sync_api", reason="the browser test needs playwright: "
                             "pip install 'ktdfb[browser-test]'")
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        pytest.skip("the browser test needs a Chromium: apt-get install chromium (Debian)")
    return pw, exe


def test_wrong_token_cannot_open_the_websocket():
    websockets = pytest.importorskip("websockets.sync.client")
    from websockets.exceptions import ConnectionClosed, InvalidHandshake

    runner = _runner()
    with serving(runner) as (_, port):
        with pytest.raises((InvalidHandshake, ConnectionClosed)):
            with websockets.connect(f"ws://127.0.0.1:{port}/ws?token=guess") as ws:
                ws.recv(timeout=5)


def _check_page_labels_reached_store_and_agent(page, runner, rec):
    sent = page.evaluate("window.ktdfb.labels")
    replies = page.evaluate("window.ktdfb.replies")     # one per label, in order
    assert len(replies) == len(sent)
    # the only refusal a scripted person can cause: a second key press on the same shown step
    assert all(r["type"] == "ack" or "already labelled" in r["message"] for r in replies), replies
    sent = [lab for lab, r in zip(sent, replies) if r["type"] == "ack"]
    assert all(r["step"] == lab["step"] for lab, r in zip(sent, [r for r in replies if r["type"] == "ack"]))
    # every accepted label is in the store, on the step the page showed, with its state and action
    rows = {r["step"]: r for r in rec["label_rows"]}
    assert len(rows) == len(sent)
    for lab in sent:
        row = rows[lab["step"]]
        assert row["label"] == lab["good"] and row["action"] == lab["action"]
        assert np.array_equal(row["state"], lab["state"])
    return sent


def test_browser_keyboard_labels_reach_the_agent_and_the_store_at_20_steps_per_second(tmp_path):
    # how many labels a scripted person manages, and how late they are applied, depend on
    # the machine's load: benchmarks/live.py measures them; this test checks what holds
    # on any machine (no accepted label lost, each on its own step, the exact posterior)
    pw, exe = _chromium()
    path = tmp_path / "live.sqlite"
    cfg_agent = "ktd-fb"
    with Store(path) as store:
        runner = LiveRunner(SessionConfig("pendulum", cfg_agent, 1.0, 1.0, seed=2, window=10),
                            steps_per_second=20.0, store=store, session_id="browser", max_steps=160,
                            keep_history=True)
        with serving(runner) as (url, _), pw.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
            page = browser.new_context(bypass_csp=True).new_page()   # the harness evaluates scripts
            page.goto(url)
            page.wait_for_function("window.ktdfb.frame !== null", timeout=15000)
            drive(page, runner, 60, lambda s, a: pendulum_heuristic(s) == a)
            page.wait_for_function("window.ktdfb.ended !== undefined", timeout=30000)
            page.screenshot(path=str(tmp_path / "page.png"))
            rec = store.session("browser")
            sent = _check_page_labels_reached_store_and_agent(page, runner, rec)
            browser.close()
    # labels were given and arrived (every accepted one is in the store: checked above)
    assert len(sent) > 0 and len(runner.latencies) == len(sent)
    # each label moved the posterior exactly as ktd_update + feedback_update predict
    mu, Sigma = _pure_replay(runner.session.config, runner.history)
    assert np.abs(runner.session.agent.mu - mu).max() < 1e-9
    assert np.abs(runner.session.agent.Sigma - Sigma).max() < 1e-9
    # and replay from the store gives the final posterior bit for bit
    assert replay_session(rec).agent.posterior_digest() == rec["final_digest"]
    # each label was applied at its own step's update: the history records it there
    labelled = {r.step: r.label for r in runner.history if r.label is not None}
    assert labelled == {lab["step"]: lab["good"] for lab in sent}


def test_browser_shows_the_agents_questions_under_a_label_budget(tmp_path):
    pw, exe = _chromium()
    path = tmp_path / "live.sqlite"
    steps, budget = 200, 0.2
    with Store(path) as store:
        runner = LiveRunner(SessionConfig("pendulum", "ktd-fb", seed=4, window=6, label_budget=budget),
                            steps_per_second=20.0, store=store, session_id="ask", max_steps=steps, keep_history=True)
        with serving(runner) as (url, _), pw.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
            page = browser.new_context(bypass_csp=True).new_page()
            page.goto(url)
            page.wait_for_function("window.ktdfb.frame !== null", timeout=15000)
            # a person who answers the questions (the reference's verdict) and labels every
            # 25th step besides, asked or not; each press waits for the page's own marker
            done = set()
            while not runner.ended:
                f = page.evaluate("window.ktdfb.frame && {step: window.ktdfb.frame.step, asked: "
                                  "!document.getElementById('ask').hidden, state: window.ktdfb.frame.state, "
                                  "action: window.ktdfb.frame.action}")
                if f and f["step"] not in done and (f["asked"] or f["step"] % 25 == 0):
                    good = pendulum_heuristic(np.array(f["state"])) == f["action"]
                    page.keyboard.press("g" if good else "b")
                    done.add(f["step"])
                else:
                    page.wait_for_timeout(5)
            page.wait_for_function("window.ktdfb.ended !== undefined", timeout=30000)
            shown = page.evaluate("window.ktdfb.asked")
            counters = page.evaluate("[qasked, qanswered, qmissed].map((e) => +e.textContent)")
            rec = store.session("ask")
            browser.close()
    asked = rec["asked"]
    # questions at the budget's rate, each marked on the page as it was shown, and logged
    assert abs(len(asked) - budget * steps) <= 0.1 * budget * steps and set(shown) <= set(asked)
    assert asked == runner.session.asked_steps and counters[0] == len(shown)
    # an answered question reached its own step's update; a label on an unasked step counts
    by_step = {r.step: r for r in runner.history}
    answered = [t for t in asked if by_step[t].label is not None]
    assert answered and all(by_step[t].label == rec["labels"][t] for t in answered)
    unasked = [t for t in rec["labels"] if t not in set(asked)]
    assert unasked and all(by_step[t].label is not None for t in unasked)
    assert runner.session.labels_given == len(rec["labels"])
    # replay: the same questions and the same posterior, bit for bit
    again = replay_session(rec)
    assert again.asked_steps == asked
    assert again.agent.posterior_digest() == rec["final_digest"]


def test_a_page_that_reloads_mid_session_shows_its_history(tmp_path):
    pw, exe = _chromium()
    runner = LiveRunner(SessionConfig("pendulum", "ktd-fb", seed=1, window=6), steps_per_second=30.0,
                        session_id="reload")
    with serving(runner) as (url, _), pw.sync_playwright() as p:
        browser, page = _open_page(p, exe, url)
        drive(page, runner, 6, lambda s, a: pendulum_heuristic(s) == a)
        page.wait_for_function("window.ktdfb.frame.finished >= 2", timeout=30000)
        page.click("#pause")
        page.wait_for_function("window.ktdfb.ui.paused && window.ktdfb.pending.length === 0", timeout=10000)
        before = page.evaluate("({curve: window.ktdfb.curve.filter((p, i, c) => p[1] > 0 && (i === 0 || "
                               "p[1] !== c[i - 1][1])),"
                               " marks: window.ktdfb.marks.map((m) => [m.step, m.good]),"
                               " accepted: +accepted.textContent, finished: +finished.textContent})")
        page.reload()
        page.wait_for_function("window.ktdfb.history !== undefined && window.ktdfb.frame !== null", timeout=15000)
        after = page.evaluate("({curve: window.ktdfb.curve, marks: window.ktdfb.marks.map((m) => [m.step, m.good]),"
                              " accepted: +accepted.textContent, refused: +refused.textContent,"
                              " finished: +finished.textContent})")
        browser.close()
    # the curve's episode ends, the label ticks and the counters are those the page had
    ends = [list(p) for p in runner.curve]
    assert before["curve"] == ends and after["curve"][:len(ends)] == ends
    assert after["curve"][len(ends):] in ([], [[runner.session.t, runner.session.finished]])
    assert after["finished"] == before["finished"] == runner.session.finished > 0
    assert sorted(map(tuple, after["marks"])) == sorted(map(tuple, before["marks"])) == sorted(runner.marks)
    assert after["accepted"] == before["accepted"] == len(runner.marks) > 0 and after["refused"] == runner.refused


@pytest.mark.slow
def test_scripted_person_through_the_page_learns_like_the_simulated_trainer(tmp_path):
    # the pendulum, 1000 steps at 40 steps/s: the person gives the reference's verdict
    pw, exe = _chromium()
    n = 1000
    runner = LiveRunner(SessionConfig("pendulum", "ktd-fb", 1.0, 1.0, seed=5, window=10),
                        steps_per_second=40.0, max_steps=n)
    with serving(runner) as (url, _), pw.sync_playwright() as p:
        browser, page = _open_page(p, exe, url)
        drive(page, runner, 120, lambda s, a: pendulum_heuristic(s) == a)
        page.wait_for_function("window.ktdfb.ended !== undefined", timeout=15000)
        browser.close()
    sim = Session(SessionConfig("pendulum", "ktd-fb", 1.0, 1.0, seed=5, window=10))
    trainer = SimulatedTrainer(pendulum_heuristic, 1.0, 1.0, seed=sim.trainer_seed)
    for _ in range(n):
        sim.step(trainer)
    live_failures, sim_failures = runner.session.finished, sim.finished
    print(f"failures in {n} steps: through the page {live_failures}, simulated trainer {sim_failures}")
    assert abs(live_failures - sim_failures) <= max(2, 0.3 * sim_failures), (live_failures, sim_failures)


def _wait(pred, timeout=15.0, what="condition"):
    t0 = time.time()
    while not pred():
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def _until(page, expr, timeout=15.0):
    """Poll a page expression from here (the page's CSP forbids the eval that
    wait_for_function uses)."""
    _wait(lambda: page.evaluate(expr), timeout, expr)


def test_browser_pause_resume_labels_speed_and_drawing(tmp_path):
    pw, exe = _chromium()
    runner = LiveRunner(SessionConfig("pendulum", "ktd-fb-unknown", seed=3, window=10),
                        steps_per_second=5.0, token="tok")
    with serving(runner) as (url, _), pw.sync_playwright() as p:
        time.sleep(0.5)
        assert runner.session.t == 0                       # nobody watching yet: no step taken
        browser = p.chromium.launch(executable_path=exe, headless=True, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1100, "height": 760})   # the page's own CSP applies
        page.goto(url)
        _until(page, "window.ktdfb.frame !== null && window.ktdfb.frame.step >= 2", 20)
        # the achieved speed is shown beside the asked one
        _until(page, "document.getElementById('status').textContent.includes('achieved')", 20)
        box = "(() => { const r = document.getElementById('faster').getBoundingClientRect(); return [r.x, r.y]; })()"
        where = page.evaluate(box)
        # pause (space) shows its state, stops the clock; resume (the button) starts it again
        page.keyboard.press(" ")
        _until(page, "document.getElementById('pauseLabel').textContent === 'resume'")
        assert page.evaluate(box) == where          # the controls do not move when a button's text changes
        _wait(lambda: runner.paused, what="the server pausing")
        _until(page, "document.getElementById('status').textContent.includes('paused')")
        t_paused = runner.session.t
        time.sleep(0.6)
        assert runner.session.t == t_paused
        # labels while paused: the shown step is open; a second label on it is refused, saying why
        page.keyboard.press("g")
        _until(page, "window.ktdfb.counts.accepted === 1")
        assert "accepted" in page.inner_text("#flash") and page.inner_text("#given") == "1"
        page.keyboard.press("b")
        _until(page, "window.ktdfb.counts.refused === 1")
        assert "already labelled" in page.inner_text("#flash") and page.inner_text("#refused") == "1"
        page.click("#pause")
        _until(page, "document.getElementById('pauseLabel').textContent === 'pause'")
        _wait(lambda: not runner.paused and runner.session.t > t_paused + 1, what="the session resuming")
        # three quick ] presses compound on the last requested speed: 5 * 1.5^3
        for _ in range(3):
            page.keyboard.press("]")
        _until(page, "window.ktdfb.ui.sps === 16.88")
        _wait(lambda: runner.sps == 16.88, what="the server's speed")
        # the page draws the pendulum on its canvas, the learning curve and the posterior's legend
        _until(page, "window.ktdfb.curve.length >= 3")
        inked = page.evaluate("""(() => { const c = document.getElementById('view');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
            let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n; })()""")
        assert inked > 500
        assert "fewer failures are better" in page.inner_text("#better")
        assert "probability" in page.inner_text("#legend")
        page.screenshot(path=str(tmp_path / "page.png"), full_page=True)
        # the page closes: the clock holds again
        page.close()
        _wait(lambda: not runner.clients, what="the page disconnecting")
        t_closed = runner.session.t
        time.sleep(0.8)
        assert runner.session.t == t_closed
        browser.close()


def test_a_large_agent_is_stored_in_parts_and_read_back_whole(tmp_path, monkeypatch):
    from ktdfb.experiments import store as store_module

    monkeypatch.setattr(store_module, "CHUNK", 1000)      # parts of 1000 bytes: an octopus agent's 1 GB, in small
    runner = LiveRunner(SessionConfig("pendulum", "ktd-fb-unknown", window=2), session_id="big",
                        store=Store(tmp_path / "s.sqlite"), max_steps=30)
    for _ in range(30):
        frame = runner.advance()
        runner.session.label(frame["step"], frame["action"] == 1)
    runner.finish()
    buf = __import__("io").BytesIO()
    runner.session.agent.save(buf, domain="pendulum")
    runner.store.close()
    with Store(tmp_path / "s.sqlite", readonly=True) as st:
        rec = st.session("big")
        (parts,) = st._query("SELECT count(*) FROM session_chunks")[0]
    assert parts > 10 and rec["agent"] == buf.getvalue()
    assert replay_session(rec).agent.posterior_digest() == rec["final_digest"]


def test_a_posterior_over_the_limit_keeps_its_means_and_replay_rebuilds_it(tmp_path, monkeypatch, capsys):
    from ktdfb.agents import load_agent, load_greedy
    from ktdfb.frontends.cli import main
    from ktdfb.runs.evaluation import load_trained
    from ktdfb.frontends.live import server as server_module
    from ktdfb.domains.presets import resolve_preset

    monkeypatch.setattr(server_module, "SESSION_AGENT_BYTES", 1000)   # every posterior is over it
    path = tmp_path / "s.sqlite"
    runner = LiveRunner(SessionConfig("pendulum", "ktd-fb-unknown", window=2), session_id="m",
                        store=Store(path), max_steps=40)
    for _ in range(40):
        frame = runner.advance()
        runner.session.label(frame["step"], frame["action"] == 1)
    runner.finish()
    whole = runner.session.agent
    runner.store.close()
    with Store(path, readonly=True) as st:
        rec = st.session("m")
        store_size = len(rec["agent"])
        # the means and weights only: greedy acting is the agent's, the covariances are absent
        policy, _ = load_trained("m", store=st, greedy_only=True)
        with pytest.raises(ValueError, match="means only.*replay m --store .*--save-agent"):
            load_trained("m", store=st)
    features = resolve_preset("pendulum").features()
    with pytest.raises(ValueError, match="means only"):
        load_agent(rec["agent"], features)
    assert store_size < sum(a.nbytes for a in whole._saved_arrays().values()) / 10
    states = np.random.default_rng(1).uniform(-1, 1, size=(50, 2))
    assert [policy.greedy(s) for s in states] == [whole.greedy(s) for s in states] == \
        [load_greedy(rec["agent"], features).greedy(s) for s in states]
    out = tmp_path / "rebuilt.npz"
    assert main(["replay", "m", "--store", str(path), "--save-agent", str(out)]) == 0
    assert "identical bit for bit" in capsys.readouterr().out
    rebuilt = load_agent(out, features)
    assert rebuilt.posterior_digest() == rec["final_digest"] == whole.posterior_digest()
    with pytest.raises(SystemExit):      # never over the store it reads
        main(["replay", "m", "--store", str(path), "--save-agent", str(path)])
