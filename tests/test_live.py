"""The live view without a browser: the hub's snapshot and fan-out, the server against hostile requests, Abort as
Ctrl-C (the device safe, the run resumable), identify's feed, and report --html. The page in a real browser:
tests/test_live_browser.py."""

from __future__ import annotations

import http.client
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from conftest import sim_device_pty
from host_ilc.cli import main
from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta
from host_ilc.lab.live import (
    CLIENT_QUEUE,
    MAX_BODY,
    MAX_CONNECTIONS,
    LiveAbort,
    LiveError,
    LiveHub,
    LiveServer,
    failure_banner,
    parse_address,
)
from host_ilc.lab.rundir import RunDir
from host_ilc.lab.trial import TrialResult
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.protocol.spec import DeviceState
from host_ilc.robot.params import DEAParams

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"


def sim_url(**opts) -> str:
    q = "&".join(f"{k}={v}" for k, v in {"config": ROBOT, "speed": 20, **opts}.items())
    return f"sim://?{q}"


def new_run(tmp_path, plan, url, name="run"):
    return RunDir.create(tmp_path / name, run_meta(plan, url, "sim", None), ROBOT.read_text(), plan.params.to_toml(),
                         plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip


@pytest.fixture
def server():
    hub = LiveHub()
    srv = LiveServer(hub, "127.0.0.1", 0)
    yield srv
    srv.close()


def request(srv, method, path, headers=None, body=None):
    conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


def feed(hub, n_frames=5):
    hub.run_started({"kind": "learn", "title": "learn S", "t": [0, 1, 2], "y_d": [0, 0.1, 0.2], "rows": []})
    hub.trial_started(0, 0, [0, 1, 2], [0, 2.5, 3.0], [(0, 5)])
    hub.frames([0.1 * k for k in range(n_frames)], [0.01 * k for k in range(n_frames)])


# ---------------------------------------------------------------- the hub
def test_a_browser_that_connects_late_sees_what_one_connected_from_the_start_sees():
    hub = LiveHub()
    early = hub.subscribe()
    feed(hub)
    late = hub.subscribe()
    hub.frames([0.6, 0.7], [0.06, float("nan")])  # NaN is sent as null: JSON has no NaN
    hub.trial_ended({"itn": 0, "attempt": 0, "status": "ok", "maer": 4.2}, y=[0, 0.1, 0.19])
    hub.device_event("FOOT", sample=0, state=5)
    hub.stopped("stopped: ITN 0 done")

    def replayed(got):
        client, snapshot = got
        mirror = LiveHub()
        mirror.state = json.loads(snapshot)["state"]
        while not client.queue.empty():
            m = json.loads(client.queue.get_nowait())
            mirror._apply(m.pop("kind"), {k: v for k, v in m.items() if k != "seq"})
        return mirror.state

    final = hub.snapshot()
    assert replayed(early) == replayed(late) == final
    assert final["trial"]["frames_t"][-2:] == [0.6, 0.7] and final["trial"]["frames_x"][-1] is None
    assert final["rows"][0]["maer"] == 4.2 and final["stop"]["text"] == "stopped: ITN 0 done"


def test_a_browser_that_stops_reading_is_dropped_and_never_holds_up_the_run():
    hub = LiveHub(client_queue=8)
    stalled, _snapshot = hub.subscribe()
    reading, _ = hub.subscribe()
    for k in range(10 * CLIENT_QUEUE):  # a trial's frames, far more than a queue holds: every put returns at once
        hub.frames([k * 0.01], [0.0])
        while not reading.queue.empty():
            reading.queue.get_nowait()
    assert stalled.lagging and not reading.lagging and hub.stats["dropped_clients"] == 1
    assert hub.stats["messages"] == 10 * CLIENT_QUEUE


def test_abort_is_a_keyboard_interrupt_raised_only_where_the_run_checks():
    hub = LiveHub()
    hub.check_abort()  # nothing pressed: nothing happens
    assert hub.request_abort("test")
    with pytest.raises(KeyboardInterrupt) as exc:
        hub.check_abort()
    assert isinstance(exc.value, LiveAbort) and hub.state["abort"]["by"] == "test"
    hub.stopped("interrupted", interrupted=True)
    assert not hub.request_abort("late")  # the run has stopped: nothing to abort


@pytest.mark.parametrize(
    "fields, level, words",
    [
        ({"fault": "DeviceReset", "reason": "the device reset (EXTERNAL)"}, "fault", "reset"),
        (
            {"done": {"reason": 2}, "reason": "the device ended the trial early: HOST_SILENT after 10 knots"},
            "fault",
            "host silence",
        ),  # fmt: skip
        ({"done": {"reason": 3}, "reason": "the device ended the trial early: FAULT after 3 knots"}, "fault", "fault"),
        ({"port_lost": True, "reason": "the port is gone"}, "fault", "port is gone"),
        ({"reason": "no frames for 0.4 s"}, "warning", "ITN 3 failed"),
    ],
)
def test_a_failed_trial_raises_a_banner_that_says_what_happened(fields, level, words):
    banner = failure_banner(TrialResult(3, "failed", **fields))
    assert banner["level"] == level and words in banner["text"]
    assert failure_banner(TrialResult(3, "ok")) is None


# ---------------------------------------------------------------- the server against hostile requests
def test_only_the_pages_files_are_served_and_the_data_needs_the_token(server):
    assert request(server, "GET", "/")[0] == 200 and b"host-ilc" in request(server, "GET", "/")[1]
    for path in ("/app.js", "/style.css", "/uPlot.iife.min.js", "/uPlot.min.css", "/uPlot.LICENSE"):
        assert request(server, "GET", path)[0] == 200, path
    for path in ("/../../etc/passwd", "/%2e%2e/%2e%2e/etc/passwd", "/live.py", "/app.js/", "//etc/passwd", "/x" * 3000):
        assert request(server, "GET", path)[0] in (404, 414), path
    assert request(server, "GET", "/state")[0] == 403
    assert request(server, "GET", "/state?token=wrong")[0] == 403
    assert request(server, "GET", "/events?token=" + server.token[:-1])[0] == 403
    status, body = request(server, "GET", "/state?token=" + server.token)
    assert status == 200 and json.loads(body)["kind"] == "snapshot"
    assert request(server, "GET", "/", headers={"Host": "evil.example:8765"})[0] == 403  # DNS rebinding
    assert request(server, "PUT", "/abort")[0] == 501 and request(server, "DELETE", "/")[0] == 501
    assert request(server, "HEAD", "/")[0] == 405


def test_abort_needs_the_token_in_a_header_and_a_small_body(server):
    hub = server.hub
    token = {"X-Live-Token": server.token}
    assert request(server, "POST", "/abort")[0] == 403
    assert request(server, "POST", "/abort?token=" + server.token)[0] == 403  # not in the URL: a form cannot post it
    assert request(server, "POST", "/abort", {"X-Live-Token": "guess"})[0] == 403
    assert request(server, "POST", "/start", token)[0] == 404  # nothing else can be posted
    assert request(server, "POST", "/abort", {**token, "Content-Length": str(MAX_BODY + 1)}, b"x")[0] == 413
    assert request(server, "POST", "/abort", {**token, "Transfer-Encoding": "chunked"}, b"0\r\n\r\n")[0] == 411
    assert not hub.abort_requested.is_set()
    assert request(server, "POST", "/abort", token, b"{}")[0] == 200
    assert hub.abort_requested.is_set() and server.aborts == 1


def test_slow_and_many_clients_never_block_publishing(server):
    hub = server.hub
    feed(hub)
    sockets = []
    try:
        stalled = socket.create_connection(("127.0.0.1", server.port), timeout=5)  # streams but never reads
        sockets.append(stalled)
        stalled.sendall(f"GET /events?token={server.token} HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n".encode())
        while hub.clients < 1:
            time.sleep(0.01)
        for _ in range(MAX_CONNECTIONS + 8):  # a flood of connections that send half a request (slowloris)
            s = socket.create_connection(("127.0.0.1", server.port), timeout=5)
            try:
                s.sendall(b"GET /events?token=")
            except OSError:
                pass  # closed unanswered: the cap on connections
            sockets.append(s)
        big = [0.001 * k for k in range(500)]
        for _ in range(16 * CLIENT_QUEUE):  # far more than the stalled socket's buffers and queue hold
            hub.frames(big, big)  # each put returns at once, whatever the clients do
        assert hub.stats["messages"] > 16 * CLIENT_QUEUE and hub.stats["dropped_clients"] == 1
    finally:
        for s in sockets:
            s.close()


def test_the_loopback_is_the_default_and_another_address_needs_the_option():
    assert parse_address("127.0.0.1:8765") == ("127.0.0.1", 8765)
    assert parse_address("8766") == ("127.0.0.1", 8766) and parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("127.0.0.1:http", "127.0.0.1:70000", "[::1"):
        with pytest.raises(LiveError):
            parse_address(bad)
    with pytest.raises(LiveError, match="--live-allow-remote"):
        LiveServer(LiveHub(), "0.0.0.0", 0)
    with LiveServer(LiveHub(), "0.0.0.0", 0, allow_remote=True) as srv:
        assert srv.warning and "beyond this machine" in srv.warning
    with LiveServer(LiveHub(), "127.0.0.1", 0) as srv:
        assert srv.warning is None and srv.url.startswith(f"http://127.0.0.1:{srv.port}/?token=")
        assert len(srv.token) >= 20
        with pytest.raises(LiveError, match="in use"):
            LiveServer(LiveHub(), "127.0.0.1", srv.port)


# ---------------------------------------------------------------- Abort during a learn run = Ctrl-C
def _abort_when(srv, ready, stop):
    """POST /abort once ``ready(state)`` holds (read from /state, as a page would)."""

    def run():
        while not stop.is_set():
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{srv.port}/state?token={srv.token}", timeout=5) as r:
                    state = json.loads(r.read())["state"]
            except (OSError, urllib.error.URLError):
                return
            if ready(state):
                req = urllib.request.Request(f"http://127.0.0.1:{srv.port}/abort", method="POST",
                                             headers={"X-Live-Token": srv.token})  # fmt: skip
                urllib.request.urlopen(req, timeout=5).close()
                return
            time.sleep(0.05)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_abort_mid_trial_stops_learn_as_ctrl_c_does_and_the_run_resumes(tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    url = sim_url(speed=10)
    plan = Plan.build(LearnSettings(trajectory="S", trials=30, law="norm-optimal"), config, DEAParams.preset("default"))
    run = new_run(tmp_path, plan, url)
    hub, stop = LiveHub(), threading.Event()

    def mid_second_trial(state):
        trial = state["trial"]
        return len(state["rows"]) >= 1 and trial is not None and trial["itn"] == 1 and len(trial["frames_t"]) > 50

    with LiveServer(hub, "127.0.0.1", 0) as srv:
        aborter = _abort_when(srv, mid_second_trial, stop)
        with Link.open(url) as link:
            device = link.port.sim.device
            played = {}
            real_abort = link.abort

            def abort():  # what the camera would have filmed had the trial played on, and when it was stopped
                played.update(t=device.mocap._t.copy(), x=device.mocap._true.copy(), at=link.clock())
                real_abort()

            link.abort = abort
            try:
                with pytest.raises(LiveAbort):
                    learn(link, SimMocapSource(), plan, run, say=lambda _line: None, live=hub)
                # learn raised with the link still open: the device aborted already (output 0, feet off)
                assert device.trial is None and device.outputs() == (0, 0)
                # and the camera films the robot at 0 V from the abort on, not the rest of the trial
                after = played["t"][-1] - device.mocap.offset_s  # the end of the trial as it was armed
                _n, t, x = device.mocap.frames(after)
                later = (t - device.mocap.offset_s > played["at"] + 0.05) & (t - device.mocap.offset_s <= after)
                rest = [device.rest_displacement(tt - device.mocap.offset_s) for tt in t[later]]
                assert later.sum() > 10 and x[later] == pytest.approx(rest, abs=1e-9)
                unaborted = np.interp(t[later], played["t"], played["x"])
                assert np.abs(unaborted - x[later]).max() > 0.02  # cm: the trial would have gone on moving it
            finally:
                stop.set()
                run.unlock()
        aborter.join(10)
        state = hub.snapshot()
    rows = state["rows"]
    assert state["stop"]["interrupted"] and "--resume" in state["stop"]["text"] and "Abort" in state["stop"]["text"]
    assert rows and all(r["status"] == "ok" for r in rows) and len(rows) < plan.settings.trials
    saved = sorted(p.name for p in run.trials_dir.iterdir() if not p.name.startswith("."))
    assert saved == [r["dir"] for r in rows]  # every trial shown was saved; the aborted one was not
    more = len(rows) + 2
    assert main(["learn", "--resume", "--run-dir", str(run.path), "--trials", str(more), "--json"]) == 0
    summary = json.loads((run.path / "summary.json").read_text())
    assert [r["itn"] for r in summary["trials"]] == list(range(more)) and summary[
        "stop"
    ] == f"ITN {more - 1} done ({more} trials)"


def test_learn_feeds_the_hub_the_header_the_frames_as_they_come_and_the_rows(tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    url = sim_url(speed=20, mocap_noise_cm=0.002)
    plan = Plan.build(LearnSettings(trajectory="S", trials=2, law="norm-optimal", target_maer=0.001), config,
                      DEAParams.preset("default"))  # fmt: skip
    run = new_run(tmp_path, plan, url)
    hub = LiveHub(client_queue=100_000)
    client, _snapshot = hub.subscribe()
    with Link.open(url) as link:
        out = learn(link, SimMocapSource(), plan, run, say=lambda _line: None, live=hub)
    kinds = []
    frames_while_playing = 0
    while not client.queue.empty():
        m = client.queue.get_nowait()
        m = json.loads(m) if isinstance(m, bytes) else {"kind": "end"}
        kinds.append(m["kind"])
        if m["kind"] == "frames" and "trial_end" not in kinds:
            frames_while_playing += 1
    state = hub.snapshot()
    assert kinds[0] == "run" and kinds[-1] == "stop" and kinds.count("trial") == 2 and kinds.count("trial_end") == 2
    assert frames_while_playing > 3  # the trace grows while the trial plays, not only at its end
    h = state["header"]
    assert h["kind"] == "learn" and len(h["t"]) == plan.t.size and h["floor_maer"] == pytest.approx(plan.floor.maer)
    assert h["noise_maer"] is None or h["noise_maer"] > 0
    assert [r["maer"] for r in state["rows"]] == pytest.approx(out["maer"])
    assert len(state["trial"]["y"]) == plan.t.size and state["previous"]["itn"] == 0
    assert state["clock"]["drift_ppm"] is not None
    assert any(e["name"] == "FOOT" for e in state["events"]) and state["stop"]["text"].startswith("stopped: ITN 1")
    # frames on trial time, as learn aligns them: the last frame streamed lies within the trial
    assert 0 <= state["trial"]["frames_t"][0] and state["trial"]["frames_t"][-1] <= plan.t[-1] + 1e-6


def test_a_device_reset_mid_trial_raises_a_fault_banner(tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    url = sim_url(speed=20)
    plan = Plan.build(LearnSettings(trajectory="S", trials=2, law="norm-optimal"), config, DEAParams.preset("default"))
    run = new_run(tmp_path, plan, url)
    hub = LiveHub()
    with Link.open(url) as link:
        fired = []

        def reset_once(status):
            if status.phase == "playing" and status.itn == 1 and status.elapsed_s > 5 and not fired:
                fired.append(1)
                link.port.sim.reset()

        learn(link, SimMocapSource(), plan, run, say=lambda _line: None, status=reset_once, live=hub)
    state = hub.snapshot()
    assert fired and [r["status"] for r in state["rows"]] == ["ok", "failed", "ok"]
    assert state["banner"]["level"] == "fault" and "reset" in state["banner"]["text"]
    assert any(e["name"] == "RESET" for e in state["events"])


# ---------------------------------------------------------------- the command line
def _post_abort(url: str) -> int:
    base, _, token = url.partition("/?token=")
    req = urllib.request.Request(base + "/abort", method="POST", headers={"X-Live-Token": token})
    with urllib.request.urlopen(req, timeout=5) as r:
        return r.status


def test_cli_learn_live_abort_leaves_the_device_safe_and_exits_130(tmp_path):
    """As test_learn's SIGTERM test, with the page's Abort: the device is safe before its host-silence timeout."""
    with sim_device_pty(f"config={ROBOT}&speed=1", "--duration", "60") as (port, _):
        proc = subprocess.Popen(
            [sys.executable, "-m", "host_ilc.cli", "learn", "--port", port, "--config", str(ROBOT), "--trajectory",
             "S", "--mocap", f"csv:{tmp_path}?sync=sync", "--run-dir", str(tmp_path / "run"), "--live", ":0"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        try:
            url = None
            for line in proc.stdout:
                if line.startswith("live view: "):
                    url = line.split()[-1]
                if line.startswith("run in"):
                    break
            assert url and url.startswith("http://127.0.0.1:") and "?token=" in url
            time.sleep(2.0)  # inside the 20 s trial
            assert _post_abort(url) == 200
            _out, err = proc.communicate(timeout=10)
            assert proc.returncode == 130 and "--resume" in err, err
            with Link.open(port, hello_timeout=2.0) as dev:
                status = dev.status()
            assert status["state"] == DeviceState.READY and status["output_code"] == 0 and status["feet"] == 0, status
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)


def test_cli_live_refuses_a_remote_address_without_the_option(tmp_path, capsys):
    args = ["learn", "--port", sim_url(), "--config", str(ROBOT), "--trajectory", "S", "--trials", "1",
            "--run-dir", str(tmp_path / "run"), "--live", "0.0.0.0:0"]  # fmt: skip
    assert main(args) == 2
    assert "--live-allow-remote" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_identify_live_shows_each_trial_by_role(tmp_path):
    from host_ilc.lab import excitation
    from host_ilc.lab.idrun import identify_meta, record_signals

    config = RobotConfig.from_toml(ROBOT)
    url = sim_url(speed=20)
    dt = 1.0 / config.knot_rate_hz
    signals = [("estimation", excitation.make("sweep", dt, 6.0)),
               ("validation", excitation.make("sine", dt, 4.0))]  # fmt: skip
    run = RunDir.create(tmp_path / "id", identify_meta(url, signals, ["zeta"], "default"), ROBOT.read_text(),
                        DEAParams.preset("default").to_toml(), None, None)  # fmt: skip
    hub = LiveHub()
    with Link.open(url) as link:
        record_signals(link, config, signals, SimMocapSource(), run, say=lambda _l: None, live=hub)
    run.unlock()
    state = hub.snapshot()
    assert state["header"]["kind"] == "identify" and state["header"]["y_d"] is None
    assert [(r["role"], r["status"]) for r in state["rows"]] == [("estimation", "ok"), ("validation", "ok")]
    assert state["trial"]["label"].startswith("validation") and len(state["trial"]["frames_t"]) > 10
    assert state["stop"]["text"].startswith("recorded 2 trials")
    # and its report page: the trials by role, no MAER
    from host_ilc.lab.report_html import run_data

    data = run_data(run.path)
    assert data["state"]["header"]["kind"] == "identify" and data["state"]["header"]["t"] is None
    assert [(r["role"], r["maer"]) for r in data["state"]["rows"]] == [("estimation", None), ("validation", None)]
    assert data["trials"][1]["label"] == "validation sine 0.5 Hz" and len(data["trials"][1]["frames_t"]) > 10


# ---------------------------------------------------------------- report --html
def test_report_html_is_one_self_contained_file_with_the_runs_data(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["learn", "--port", sim_url(speed=40), "--config", str(ROBOT), "--trajectory", "S", "--trials", "3",
                 "--law", "norm-optimal", "--run-dir", str(run_dir)]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["report", str(run_dir), "--html", "--no-plot", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    path = run_dir / "report" / "report.html"
    assert out["figures"] == [str(path)]
    page = path.read_text(encoding="utf-8")
    # nothing fetched: no file or address the page loads, the licence of what it inlines is in it
    assert ' src="' not in page and ' href="uPlot' not in page and "stylesheet" not in page
    assert "Permission is hereby granted" in page and "uPlot 1.6.32" in page
    data = json.loads(page.split('<script id="hilc-data" type="application/json">')[1].split("</script>")[0])
    state = data["state"]
    assert [r["itn"] for r in state["rows"]] == [0, 1, 2] and len(data["trials"]) == 3
    assert [r["maer"] for r in state["rows"]] == pytest.approx([out["maer_by_itn"][k] for k in ("0", "1", "2")])
    assert state["stop"]["text"] == "stopped: ITN 2 done (3 trials)"
    assert len(data["trials"][-1]["frames_t"]) > 100 and len(data["trials"][-1]["y"]) == len(state["header"]["t"])
    assert main(["report", str(run_dir), str(run_dir), "--html"]) == 2
    assert "--html draws one run" in capsys.readouterr().err


def test_the_prompt_before_a_trial_is_ended_by_abort_too(monkeypatch):
    from host_ilc.cli.live import abortable_ask

    hub = LiveHub()
    # without the live view: the question on stderr (stdout is --json's), the answer a line of stdin; a stdin that
    # closes ends the run as Ctrl-C does
    r0, w0 = os.pipe()
    with os.fdopen(r0) as stdin0, os.fdopen(w0, "w") as feed0:
        err = io.StringIO()
        ask = abortable_ask(None, stdin=stdin0, stderr=err)
        feed0.write("\n")
        feed0.flush()
        assert ask("ITN 0: reset the robot, then press Enter ") == "\n"
        assert err.getvalue() == "ITN 0: reset the robot, then press Enter "
        feed0.close()
        with pytest.raises(KeyboardInterrupt):
            ask("ITN 1: reset the robot, then press Enter ")
    read, write = os.pipe()
    with os.fdopen(read) as stdin, os.fdopen(write, "w") as feed_in:
        monkeypatch.setattr(sys, "stdin", stdin)
        ask = abortable_ask(hub)
        feed_in.write("\n")
        feed_in.flush()
        assert ask("ITN 0: reset the robot, then press Enter ") == "\n"  # Enter, as input() would
        hub.request_abort("test")
        with pytest.raises(LiveAbort):
            ask("ITN 1: reset the robot, then press Enter ")  # no Enter: Abort ends the wait


def test_the_trial_reads_uploading_then_armed_then_playing_each_when_the_device_has_confirmed_it(tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    url = sim_url(speed=10)
    plan = Plan.build(LearnSettings(trajectory="S", trials=2, law="norm-optimal"), config, DEAParams.preset("default"))
    run = new_run(tmp_path, plan, url)
    hub = LiveHub(client_queue=100_000)
    client, _snapshot = hub.subscribe()
    seen = []  # (message, its phase, the device's state, whether it holds a trial, the trial's status after it)
    with Link.open(url) as link:
        device = link.port.sim.device
        publish = hub.publish

        def watched(kind, data):
            state, holds = device.state, device.trial is not None  # before the page is told
            publish(kind, data)
            if kind in ("trial", "phase"):
                seen.append((kind, data.get("phase"), state, holds, hub.snapshot()["trial"]["status"]))

        hub.publish = watched
        learn(link, SimMocapSource(), plan, run, say=lambda _line: None, live=hub)
    assert [s[4] for s in seen] == ["uploading", "armed", "playing"] * 2
    for kind, phase, state, holds, _status in seen:
        if kind == "trial":  # told before the upload: nothing armed on the device yet
            assert not holds and state in (DeviceState.IDLE, DeviceState.READY)
        elif phase == "armed":  # ARM acknowledged with the table's length: the device holds the trial
            assert holds and state in (DeviceState.ARMED, DeviceState.RUNNING)
        else:  # TRIAL_STARTED came: the device plays (or, on a slow host, has played) it
            assert state != DeviceState.ARMED
    kinds = []
    while not client.queue.empty():
        m = json.loads(client.queue.get_nowait())
        if m["kind"] in ("trial", "phase", "trial_end"):
            kinds.append(m.get("phase", m["kind"]))
    assert kinds == ["trial", "armed", "playing", "trial_end"] * 2
    assert hub.snapshot()["trial"]["status"] == "ok"
    with pytest.raises(ValueError, match="trial phase 'done': one of uploading, armed, playing"):
        hub.trial_phase("done")
