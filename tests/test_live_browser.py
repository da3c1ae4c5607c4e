"""The live view in a real browser: headless Chromium (Debian's ``chromium`` and ``chromium-driver``, driven by
selenium through the installed driver: nothing is downloaded) loads the page during a learn run on ``sim://``,
sees the trace grow and the MAER table fill, clicks Abort (confirming), and the run stops as after Ctrl-C with
the device's outputs safe; the run then resumes. A screenshot of the page is saved under the test's tmp
directory and copied to ``tests/artifacts/live-view.png``. ``report --html``'s page is loaded from its file too.

Skipped where chromium, its driver or selenium are missing; in CI (``CI`` set, where ``.ci/run`` installs them)
they fail instead.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import threading
import time
from pathlib import Path

import pytest

from host_ilc.cli import main
from host_ilc.device.link import Link
from host_ilc.firmware.robotconfig import RobotConfig
from host_ilc.lab.learn import LearnSettings, Plan, learn, run_meta
from host_ilc.lab.live import IN_PROGRESS, LiveAbort, LiveHub, LiveServer
from host_ilc.lab.rundir import RunDir
from host_ilc.measurement.sources import SimMocapSource
from host_ilc.robot.params import DEAParams

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
ROBOT = ROOT / "examples" / "robot.toml"
ARTIFACTS = ROOT / "tests" / "artifacts"
CHROMIUM = ("/usr/bin/chromium", "chromium")
DRIVER = ("/usr/bin/chromedriver", "chromedriver")
#: generous waits for a loaded 2-core CI machine; nothing is timed, they only bound a hang
WAIT_S = 90


def _which(names) -> str | None:
    for name in names:
        found = shutil.which(name) if "/" not in name else (name if os.access(name, os.X_OK) else None)
        if found:
            return found
    return None


def browser_missing() -> str | None:
    if importlib.util.find_spec("selenium") is None:
        return "selenium is not installed (pip install '.[dev]')"
    if _which(CHROMIUM) is None:
        return "Debian's chromium is not installed (apt-get install chromium chromium-driver)"
    if _which(DRIVER) is None:
        return "chromedriver is not installed (apt-get install chromium-driver)"
    return None


@pytest.fixture
def browser():
    why = browser_missing()
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the browser tests: {why} (.ci/run installs them)")
        pytest.skip(why)
    os.environ["SE_OFFLINE"] = "true"  # Selenium Manager never fetches a browser or a driver
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = _which(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1400,1500", "--no-first-run", "--disable-extensions"):  # fmt: skip
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(executable_path=_which(DRIVER)), options=options)
    driver.set_page_load_timeout(WAIT_S)
    try:
        yield driver
    finally:
        driver.quit()


def show(driver, expression: str):
    return driver.execute_script(f"return ({expression})")


def wait_for(driver, expression: str, what: str, timeout: float = WAIT_S):
    """Poll the JavaScript ``expression`` in the page until it is truthy; returns its value."""
    deadline = time.monotonic() + timeout
    while True:
        value = show(driver, expression)
        if value:
            return value
        if time.monotonic() > deadline:
            errors = driver.execute_script("return window.hilcLive ? window.hilcLive.errors : 'no app'")
            raise AssertionError(f"the page never showed {what} (page errors: {errors})")
        time.sleep(0.1)


#: what the page shows, as JavaScript expressions: the current trial's frames, the MAER table's rows, the run's state
FRAMES = "Number((document.getElementById('frames-count') || {}).textContent || 0)"
ROWS = "document.querySelectorAll('#maer-table tbody tr').length"
STATE = "document.body.dataset.runState"


def save_screenshot(driver, tmp_path, name: str) -> Path:
    shot = tmp_path / name
    driver.save_screenshot(str(shot))
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shutil.copy(shot, ARTIFACTS / name)
    print(f"screenshot: {shot} (copied to {ARTIFACTS / name})")
    return shot


def test_the_page_shows_a_learn_run_live_and_its_abort_stops_it_safely(browser, tmp_path):
    config = RobotConfig.from_toml(ROBOT)
    url = f"sim://?config={ROBOT}&speed=10&mocap_noise_cm=0.002"
    plan = Plan.build(LearnSettings(trajectory="S", trials=40, law="norm-optimal"), config, DEAParams.preset("default"))
    plan.noise_cm = 0.002
    run = RunDir.create(tmp_path / "run", run_meta(plan, url, "sim", None), ROBOT.read_text(), plan.params.to_toml(),
                        plan.t, plan.y_d, {"gait.toml": plan.gait.to_toml()})  # fmt: skip
    plan.floor  # noqa: B018 (predicted before the run, as learn's command does)
    hub = LiveHub()
    seen: dict = {}
    failure: list[BaseException] = []

    def drive(page_url):
        try:
            browser.get(page_url)
            wait_for(browser, "window.hilcLive && window.hilcLive.connected", "the stream connected")
            wait_for(browser, f"{ROWS} >= 2", "two rows in the MAER table")
            # the trace grows while a trial plays: two readings of its frame count, the second larger
            # (the first early in a trial: S has about 2 400 frames, so the count goes on growing within it)
            first = wait_for(browser, f"{FRAMES} > 20 && {FRAMES} < 1200 && {FRAMES}",
                             "frames arriving")  # fmt: skip
            seen["frames"] = (first, wait_for(browser, f"{FRAMES} > {first} && {FRAMES}",
                                              "the trace growing"))  # fmt: skip
            seen["rows"] = show(browser, ROWS)
            seen["errors_before"] = browser.execute_script("return window.hilcLive.errors")
            seen["screenshot"] = save_screenshot(browser, tmp_path, "live-view.png")
            browser.find_element("id", "abort").click()
            alert = browser.switch_to.alert  # the confirmation
            seen["confirm"] = alert.text
            alert.accept()
            seen["state"] = wait_for(browser, f"{STATE} === 'interrupted' && {STATE}",
                                     "the run interrupted")  # fmt: skip
            seen["banner"] = browser.find_element("id", "banner").text
            seen["abort_label"] = browser.find_element("id", "abort").text
            save_screenshot(browser, tmp_path, "live-view-aborted.png")
        except BaseException as exc:  # noqa: BLE001 (reported by the main thread)
            failure.append(exc)
            hub.request_abort("the test, after a failure")  # never leave the run playing its 40 trials

    with LiveServer(hub, "127.0.0.1", 0) as server:
        driver_thread = threading.Thread(target=drive, args=(server.url,), daemon=True)
        driver_thread.start()
        with Link.open(url) as link:
            link.check_config(config)
            device = link.port.sim.device
            try:
                with pytest.raises(LiveAbort):
                    learn(link, SimMocapSource(), plan, run, say=lambda _line: None, live=hub)
            finally:
                run.unlock()
        # the link closed as after Ctrl-C: the device aborted the trial, its outputs are safe
        assert device.trial is None and device.outputs() == (0, 0)
        driver_thread.join(WAIT_S)
    if failure:
        raise failure[0]
    assert seen["frames"][1] > seen["frames"][0] > 20 and seen["rows"] >= 2
    assert "Abort ITN" in seen["confirm"] and "output 0, feet off" in seen["confirm"]
    assert "interrupted (Abort on the live view)" in seen["banner"] and "--resume" in seen["banner"]
    assert seen["errors_before"] == [] and browser.execute_script("return window.hilcLive.errors") == []
    assert seen["screenshot"].stat().st_size > 20_000
    rows = hub.snapshot()["rows"]
    assert rows and len(rows) < 40
    # the run resumes where it stopped
    more = len(rows) + 1
    assert main(["learn", "--resume", "--run-dir", str(run.path), "--trials", str(more), "--json"]) == 0
    summary = json.loads((run.path / "summary.json").read_text())
    assert [r["itn"] for r in summary["trials"]] == list(range(more))


def test_the_report_html_page_draws_the_run_from_its_file_alone(browser, tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert main(["learn", "--port", f"sim://?config={ROBOT}&speed=40&mocap_noise_cm=0.002", "--config", str(ROBOT),
                 "--trajectory", "S", "--trials", "3", "--law", "norm-optimal", "--run-dir", str(run_dir)]) == 0  # fmt: skip
    assert main(["report", str(run_dir), "--html", "--no-plot"]) == 0
    capsys.readouterr()
    browser.get((run_dir / "report" / "report.html").as_uri())
    assert (
        wait_for(browser, "window.hilcLive && window.hilcLive.renders > 0 && window.hilcLive.mode", "a render")
        == "static"
    )
    assert show(browser, ROWS) == 3 and show(browser, STATE) == "stopped"
    assert show(browser, FRAMES) > 100  # the last trial's frames
    assert not browser.find_element("id", "abort").is_displayed()  # a report aborts nothing
    options = browser.find_elements("css selector", "#trial-select option")
    assert [o.text.split()[1] for o in options] == ["0", "1", "2"]
    assert browser.execute_script("return window.hilcLive.errors") == []
    save_screenshot(browser, tmp_path, "report-html.png")


def test_the_page_says_when_its_address_lacks_the_runs_token(browser):
    with LiveServer(LiveHub(), "127.0.0.1", 0) as server:
        base = server.url.split("?")[0]
        browser.get(base)
        assert "has no token" in wait_for(browser, "document.getElementById('banner').textContent", "a banner")
        browser.get(base + "?token=not-this-runs")
        text = wait_for(
            browser, "window.hilcLive.refused && document.getElementById('banner').textContent", "a refusal"
        )
        assert "refused this page" in text and not browser.find_element("id", "abort").is_enabled()
        assert server.refused.get(403, 0) >= 1


def test_the_page_says_uploading_armed_playing_as_the_hub_does_and_aborted_after_abort(browser):
    """The page's app.js applies the hub's messages as LiveHub._apply does: each state the trial goes through is
    the one the hub's snapshot holds, in the trial's title and the device row."""
    hub = LiveHub()
    trial_state = "document.getElementById('trial-state').textContent"
    device_row = "Array.from(document.querySelectorAll('#status-table tr')).map(r => r.textContent).join('|')"
    with LiveServer(hub, "127.0.0.1", 0) as server:
        hub.run_started({"kind": "learn", "title": "learn S", "t": [0, 1, 2], "y_d": [0, 0.1, 0.2], "rows": []})
        browser.get(server.url)
        wait_for(browser, "window.hilcLive && window.hilcLive.connected", "the stream connected")
        shown = []
        for step in IN_PROGRESS:  # the hub's list: a state app.js does not know would not show
            if step == IN_PROGRESS[0]:
                hub.trial_started(0, 0, [0, 1, 2], [0, 2.5, 3.0], [(0, 5)])
            else:
                hub.trial_phase(step)
            want = hub.snapshot()["trial"]["status"]
            shown.append((want, wait_for(browser, f"{trial_state} === '{want}' && {trial_state}", f"'{want}'")))
            row = show(browser, device_row)
            assert ("uploading the table" in row) == (step == "uploading"), row
            assert ("armed: the trial starts" in row) == (step == "armed"), row
        hub.request_abort("the test")
        hub.stopped("interrupted (Abort on the live view): the device aborts the trial", interrupted=True)
        aborted = hub.snapshot()["trial"]["status"]
        shown.append((aborted, wait_for(browser, f"{trial_state} === '{aborted}' && {trial_state}", "'aborted'")))
        assert "aborted: output 0, feet off" in show(browser, device_row)
    assert shown == [(s, s) for s in IN_PROGRESS] + [("aborted",) * 2]
    assert IN_PROGRESS == ("uploading", "armed", "playing")
    assert browser.execute_script("return window.hilcLive.errors") == []
