"""The operator console in a real browser: headless Chromium (Selenium) on ``shakerlab console``
with the simulated rig.

The page is read through the testability convention only (``data-rig-state``,
``data-leg``, ``data-telemetry-seq``, ``data-action``, ``data-iteration``). The numbers
checked come from outside the console: the setpoints of the drives played (a 5 mm hold,
home), the run file the replication wrote.

Two console processes serve the module (starting one costs seconds of imports): one paced
to the wall clock, bound beyond loopback with a token (the live legs, abort and e-stop
tests open it with the token), and one unpaced for the replication; one browser serves
every test, a second joins for the e-stop. The replication runs once, first, and its
report is checked last, so that the report thread's work overlaps the paced plays.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support.ui import Select
from test_workflow import short_target

from shakerlab import io
from shakerlab.console.browser import ConsoleProcess, chromium, wait_for
from shakerlab.signals import Channel, TimeHistory

# one worker runs the whole module (pytest-xdist --dist loadgroup, see pyproject.toml): the two
# consoles, the browser and the replication are module fixtures the tests share
pytestmark = pytest.mark.xdist_group("console-browser")

FS = 800.0
HOLD_MM = 5.0


def _drive(path: Path, legs_m: np.ndarray) -> None:
    io.write(path, TimeHistory(legs_m, FS, [Channel(f"leg{k + 1}", "m") for k in range(6)]))


def _hold_drive(path: Path) -> None:
    """Every leg: a raised-cosine ramp to +5 mm over 0.5 s, 1.5 s at +5 mm, a ramp home over 0.5 s."""
    k = int(FS / 2)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    x = np.concatenate([ramp, np.ones(int(1.5 * FS)), ramp[::-1], np.zeros(10)]) * HOLD_MM * 1e-3
    _drive(path, np.tile(x[:, None], 6))


def _sine_drive(path: Path, seconds: float = 40.0) -> None:
    """Every leg 8 mm at 0.5 Hz (legs in three phases), faded in and out over 1 s."""
    t = np.arange(int(seconds * FS)) / FS
    fade = np.clip(np.minimum(t, t[-1] - t), 0.0, 1.0)
    x = np.column_stack([8e-3 * fade * np.sin(2 * np.pi * 0.5 * t + k * np.pi / 3) for k in range(6)])
    _drive(path, x)


TOKEN = "t0k3n-" + "x" * 26


def _sim_folder(tmp_path_factory, name: str):
    """A runs folder with a 6 s target."""
    folder = tmp_path_factory.mktemp(name)
    (folder / "runs" / "targets").mkdir(parents=True)
    short_target(folder / "runs" / "targets" / "short.h5", seconds=6.0)
    return folder


@pytest.fixture(scope="module")
def consoles(tmp_path_factory):
    """Two consoles on the simulated rig, started together: unpaced with a 6 s target; and
    paced to the wall clock with two drives to play, bound beyond loopback (0.0.0.0) with a
    token (its ``url`` is then its loopback address)."""
    sim = _sim_folder(tmp_path_factory, "console-sim")
    rt = tmp_path_factory.mktemp("console-rt")
    (rt / "runs" / "drives").mkdir(parents=True)
    _hold_drive(rt / "runs" / "drives" / "hold.h5")
    _sine_drive(rt / "runs" / "drives" / "sine.h5")
    (rt / "token").write_text(TOKEN + "\n")
    started = [ConsoleProcess(sim, "--runs", "runs", wait=False),
               ConsoleProcess(rt, "--runs", "runs", "--realtime", "--token-file", str(rt / "token"),
                              "--http", "0.0.0.0:0", wait=False)]
    try:
        sim_console, realtime_console = (c.wait_ready() for c in started)
        assert realtime_console.url.startswith("http://0.0.0.0:")
        realtime_console.url = realtime_console.url.replace("0.0.0.0", "127.0.0.1")
        yield sim_console, realtime_console
    finally:
        codes = [(c.stop(), c.folder) for c in started]
    for code, folder in codes:
        assert code == 0, (folder / "console.log").read_text()


@pytest.fixture(scope="module")
def sim_console(consoles):
    return consoles[0]


@pytest.fixture(scope="module")
def realtime_console(consoles):
    return consoles[1]


@pytest.fixture(scope="module")
def browser():
    d = chromium()
    yield d
    d.quit()


@pytest.fixture
def second_browser():
    d = chromium()
    yield d
    d.quit()


# --------------------------------------------------------------------------- page helpers
def state(d) -> str:
    return d.find_element(By.CSS_SELECTOR, "[data-rig-state]").get_attribute("data-rig-state")


def legs_mm(d) -> list[float]:
    """The six leg readouts, mm, read at one instant (one script, not six round trips)."""
    texts = d.execute_script("return [1, 2, 3, 4, 5, 6].map("
                             "k => document.querySelector(`[data-leg=\"${k}\"]`).textContent.trim());")
    return [float(t) if t not in ("", "–") else float("nan") for t in texts]


def seq(d) -> int:
    return int(d.find_element(By.CSS_SELECTOR, "[data-telemetry-seq]").get_attribute("data-telemetry-seq"))


def job_text(d) -> str:
    return d.find_element(By.ID, "job").text


def open_page(d, url: str, name: str, token: str | None = None) -> None:
    d.get(f"{url}?name={name}" + (f"&token={token}" if token else ""))
    wait_for(lambda: seq(d) > 0, 15, "the first telemetry update")


def take_control(d) -> None:
    d.find_element(By.ID, "control-btn").click()
    wait_for(lambda: "you control" in d.find_element(By.ID, "control-text").text, 5, "control of the rig")


def release_control(d) -> None:
    if "you control" in d.find_element(By.ID, "control-text").text:
        d.find_element(By.ID, "control-btn").click()
        wait_for(lambda: "you control" not in d.find_element(By.ID, "control-text").text, 5, "control released")


def play(d, drive: str) -> None:
    wait_for(lambda: drive in [o.text for o in Select(d.find_element(By.ID, "drive")).options], 5, f"drive {drive}")
    Select(d.find_element(By.ID, "drive")).select_by_visible_text(drive)
    d.find_element(By.CSS_SELECTOR, '[data-action="play"]').click()
    wait_for(lambda: state(d) == "playing", 15, "the rig playing")


def send(d, op: str, args: dict | None = None) -> dict:
    """A console message from the page's own connection; the reply (ok or error)."""
    return d.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "window.shakerlabConsole.send(arguments[0], arguments[1]).then("
        "r => done({ok: true, result: r}), e => done({ok: false, type: e.type, message: e.message}));",
        op, args or {})


# --------------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def replication(sim_console, browser, tmp_path_factory):
    """A replication started from the page (a 6 s target, 2-20 Hz, a short identification,
    3 iterations): the iteration rows as the page showed them, when and during which job
    state, and the run folder. The page's screenshot is saved (``SHAKERLAB_SCREENSHOT=F``
    copies it to F: the README's picture)."""
    d = browser
    open_page(d, sim_console.url, "operator")
    take_control(d)
    wait_for(lambda: "targets/short.h5" in [o.text for o in Select(d.find_element(By.ID, "target")).options],
             5, "the target in the list")
    Select(d.find_element(By.ID, "target")).select_by_visible_text("targets/short.h5")
    d.find_element(By.CSS_SELECTOR, "#options summary").click()
    for field, value in (("max-iterations", "3"), ("band-lo", "2"), ("band-hi", "20"),
                         ("realisations", "2"), ("steps", "1")):
        e = d.find_element(By.ID, field)
        e.clear()
        e.send_keys(value)
    Select(d.find_element(By.ID, "period")).select_by_visible_text("1024")
    d.find_element(By.CSS_SELECTOR, '[data-action="replicate"]').click()
    seen: dict[str, tuple[float, str]] = {}
    t0 = time.monotonic()
    while time.monotonic() - t0 < 180:
        job = job_text(d)
        for row in d.find_elements(By.CSS_SELECTOR, "[data-iteration]"):
            seen.setdefault(row.get_attribute("data-iteration"), (time.monotonic() - t0, job))
        if job.startswith("replicate") and ("done" in job or "failed" in job):
            break
        time.sleep(0.05)
    shown = {k: [c.text for c in d.find_elements(By.CSS_SELECTOR, f'[data-iteration="{k}"] td')] for k in seen}
    d.set_window_size(1400, 1500)      # the whole page: traces, convergence, PSD, the iteration table
    time.sleep(1.0)
    shot = tmp_path_factory.mktemp("screenshot") / "console.png"
    d.save_screenshot(str(shot))
    d.set_window_size(1400, 1000)
    if os.environ.get("SHAKERLAB_SCREENSHOT"):
        shutil.copy(shot, os.environ["SHAKERLAB_SCREENSHOT"])
    release_control(d)
    runs = [p for p in (sim_console.folder / "runs").iterdir() if (p / "run.h5").is_file()]
    return {"job": job_text(d), "seen": seen, "cells": shown, "runs": runs}


def test_replication_from_the_page_shows_iteration_rows_as_they_complete(replication):
    from shakerlab.runfile import RunFile

    assert "done" in replication["job"], replication["job"]
    seen = replication["seen"]
    # the rows came one by one while the replication ran, not all at the end
    assert list(seen) == ["1", "2", "3"], seen
    assert all("running" in job for _t, job in seen.values()), seen
    assert seen["1"][0] < seen["2"][0] < seen["3"][0]
    # each row holds the true RMS error ratios the run file stored for that iteration
    assert len(replication["runs"]) == 1
    run = RunFile(replication["runs"][0] / "run.h5")
    for k in ("1", "2", "3"):
        _channels, dofs, _summary = run.iteration_indicators(int(k))   # the target's DOFs, iterated
        stored = [float(v) for v in dofs.rms_ratio]
        shown = [float(c) for c in replication["cells"][k][1:1 + len(stored)]]
        assert shown == pytest.approx(stored, abs=6e-5), (k, shown, stored)
        # then the worst, the status, the model error (from the second play on) and where the
        # worst DOF's error lies, as the run file has them
        model_cell, where_cell = replication["cells"][k][-2:]
        missed = _summary.get("model_error")
        if missed is None:
            assert k == "1" and model_cell == "–", (k, model_cell)
        else:
            name = max(missed, key=missed.get)
            assert model_cell == f"{name} {missed[name]:.2f}", (k, model_cell, missed)
        _dof, band, e_share, t_share = dofs.error_location()
        assert where_cell == f"{band} {100 * e_share:.0f} % (target {100 * t_share:.1f} %)", (k, where_cell)


def test_page_shows_the_live_legs_of_the_rig(realtime_console, browser):
    d = browser
    open_page(d, realtime_console.url, "operator", TOKEN)
    first = seq(d)
    wait_for(lambda: seq(d) >= first + 5, 5, "telemetry updates")
    assert state(d) == "disarmed"
    assert np.all(np.abs(legs_mm(d)) < 0.05), legs_mm(d)          # at home, mid-stroke
    take_control(d)
    play(d, "drives/hold.h5")
    # the drive holds every leg at +5 mm for 1.5 s: the page shows the legs there, live
    def holding():
        legs, now = np.array(legs_mm(d)), state(d)
        return (legs, now) if legs.min() > HOLD_MM - 0.2 else None

    held, now = wait_for(holding, 10, "the legs at the 5 mm hold")
    assert now == "playing"
    assert np.all(np.abs(held - HOLD_MM) < 0.2), held
    wait_for(lambda: state(d) == "disarmed", 15, "the play's end")
    assert np.all(np.abs(legs_mm(d)) < 0.1), legs_mm(d)
    assert "done" in job_text(d)
    release_control(d)


def test_abort_from_the_page_brings_the_rig_to_rest(realtime_console, browser):
    d = browser
    open_page(d, realtime_console.url, "operator", TOKEN)
    take_control(d)
    play(d, "drives/sine.h5")
    wait_for(lambda: max(np.abs(legs_mm(d))) > 3.0, 10, "the legs moving")
    d.find_element(By.CSS_SELECTOR, '[data-action="abort"]').click()
    wait_for(lambda: state(d) == "fault", 5, "the rig stopped after the abort")
    wait_for(lambda: "aborted" in job_text(d), 5, "the job aborted")
    # ramped home: every leg back at mid-stroke, and it stays there (the 40 s drive is not going on)
    wait_for(lambda: np.all(np.abs(legs_mm(d)) < 0.3), 3, "the legs home")
    time.sleep(1.0)
    assert state(d) == "fault"
    assert np.all(np.abs(legs_mm(d)) < 0.3), legs_mm(d)
    d.find_element(By.CSS_SELECTOR, '[data-action="reset"]').click()
    wait_for(lambda: state(d) == "disarmed", 5, "reset")
    release_control(d)


def test_estop_from_a_second_view_only_browser_latches(realtime_console, browser, second_browser):
    a, b = browser, second_browser
    open_page(a, realtime_console.url, "operator", TOKEN)
    open_page(b, realtime_console.url, "visitor", TOKEN)
    take_control(a)
    wait_for(lambda: "operator" in b.find_element(By.ID, "control-text").text, 5, "b seeing who controls")
    # b is view-only: its control buttons are disabled and the console refuses its control messages
    for action in ("replicate", "play", "abort", "reset"):
        assert not b.find_element(By.CSS_SELECTOR, f'[data-action="{action}"]').is_enabled(), action
    assert b.find_element(By.CSS_SELECTOR, '[data-action="estop"]').is_enabled()
    refused = send(b, "abort")
    assert not refused["ok"] and "view-only" in refused["message"], refused
    refused = send(b, "control", {"take": True})
    assert not refused["ok"] and "held by operator" in refused["message"], refused
    play(a, "drives/sine.h5")
    wait_for(lambda: max(np.abs(legs_mm(a))) > 3.0, 10, "the legs moving")
    ActionChains(b).send_keys(Keys.ESCAPE).perform()          # the e-stop's keyboard shortcut
    wait_for(lambda: state(b) == "estop" and state(a) == "estop", 3, "e-stop on both pages")
    wait_for(lambda: "estopped" in job_text(a), 5, "the job e-stopped")
    frozen = np.array(legs_mm(a))
    time.sleep(1.5)
    assert state(a) == state(b) == "estop"                      # latched
    assert np.allclose(legs_mm(a), frozen, atol=0.05)            # valves closed: nothing moves
    refused = send(b, "reset")
    assert not refused["ok"] and "view-only" in refused["message"], refused
    assert state(a) == "estop"
    a.find_element(By.CSS_SELECTOR, '[data-action="reset"]').click()
    wait_for(lambda: state(a) == "disarmed" and state(b) == "disarmed", 5, "reset by the controller")
    release_control(a)


def test_non_loopback_bind_without_a_token_is_refused(tmp_path, capsys):
    from shakerlab.cli import main

    assert main(["console", "--http", "0.0.0.0:0", "--json", str(tmp_path / "c.json"),
                 "--runs", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "refusing to serve the console on 0.0.0.0" in err and "--token-file" in err, err
    assert not (tmp_path / "c.json").exists() and not (tmp_path / "runs").exists()


def test_beyond_loopback_every_page_and_websocket_needs_the_token(realtime_console, browser):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    url = realtime_console.url
    for path in ("", "static/console.js", "runs/x/report/index.html"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(url + path, timeout=10)
        assert err.value.code == 401, path
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(f"{url}?token=wrong{TOKEN}", timeout=10)
    assert err.value.code == 401
    ws_url = url.replace("http://", "ws://") + "ws"
    with pytest.raises(InvalidStatus):
        connect(ws_url, open_timeout=10).close()
    with connect(f"{ws_url}?token={TOKEN}", open_timeout=10) as ws:
        assert json.loads(ws.recv())["type"] == "welcome"
    # a page of another site may watch (it has the token) but not take control
    with connect(f"{ws_url}?token={TOKEN}", origin="http://evil.example", open_timeout=10) as ws:
        ws.send(json.dumps({"op": "control", "id": 1, "args": {"take": True}}))
        reply = next(m for m in map(json.loads, iter(ws.recv, None)) if m["type"] == "reply")
        assert not reply["ok"] and "origin" in reply["error"]["message"]
    # the browser: the address with the token sets a cookie; the page then works without it
    browser.delete_all_cookies()
    browser.get(f"{url}?token={TOKEN}&name=watcher")
    wait_for(lambda: seq(browser) > 0, 15, "telemetry with the token cookie")
    assert browser.current_url == f"{url}?name=watcher"
    assert state(browser) == "disarmed"


def test_finished_runs_are_listed_and_their_reports_served(sim_console, replication, browser):
    """The replication's run in the page's list; its report, written in the background, served."""
    d = browser
    open_page(d, sim_console.url, "watcher")
    name = replication["runs"][0].name
    link = wait_for(lambda: d.find_elements(By.CSS_SELECTOR, f'[data-run="{name}"] a'), 240, "the report")
    html = urllib.request.urlopen(link[0].get_attribute("href"), timeout=10).read().decode()
    assert "Replication report" in html and "not converged" in html
