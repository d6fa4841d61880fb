"""``shakerlab bench --only console``: what the operator console costs and how live it is.

Measured with the real page in headless Chromium (:mod:`shakerlab.console.browser`) on
``shakerlab console`` processes with the simulated rig:

* **telemetry at the page**: a paced (``--realtime``) play of a 0.5 Hz sine drive; the
  page counts the telemetry messages it renders per second;
* **rig -> page latency**: for every message that carries a new reading of the rig, the
  time from the reading (the status read in the rig thread after a block, or by the
  monitor thread) to the end of the page's handler that displays it (same host clock);
* **overhead on a replication**: the same short replication (an 8 s excerpt of the
  bundled target IX, 2-20 Hz, a short identification, 3 iterations, the supervised
  simulated rig) run alternately by the console, with the page attached and drawing,
  and by the workflow functions in this process without any console; the workflow's own
  timer (:attr:`shakerlab.workflow.Outcome.timings` ``total``) times both; the report the
  console writes after its job is waited for before the next run. The goal is
  judged on the best run of each (the least disturbed by other load); the medians, the
  CPU time of each (the console's: its process, which runs the replication, and the
  browser's processes) and the machine's load average are reported beside it (the
  machine may be shared: there any CPU the console and the page use is taken from the
  replication's share).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

FS_FADE = 1.0
REPLICATE_ARGS: dict[str, Any] = {"target": "targets/bench.h5", "max_iterations": 3, "band": [2.0, 20.0],
                                  "period": 1024, "realisations": 2, "steps": 1}


def _loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def _write_inputs(runs: Path, rig: Any, play_seconds: float) -> Any:
    from shakerlab import io
    from shakerlab.signals import Channel, TimeHistory
    from shakerlab.workflow import default_target

    fs = rig.sample_rate
    full = default_target()
    n = int(8.0 * fs)
    start = int(20.0 * fs)
    w = np.ones(n)
    k = int(FS_FADE * fs)
    w[:k] = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    w[-k:] = w[:k][::-1]
    target = full.with_data(np.asarray(full.data)[start:start + n] * w[:, None])
    (runs / "targets").mkdir(parents=True, exist_ok=True)
    (runs / "drives").mkdir(parents=True, exist_ok=True)
    io.write(runs / "targets" / "bench.h5", target)
    t = np.arange(int((play_seconds + 2.0) * fs)) / fs
    fade = np.clip(np.minimum(t, t[-1] - t), 0.0, 1.0)
    legs = np.column_stack([8e-3 * fade * np.sin(2 * np.pi * 0.5 * t + j * np.pi / 3) for j in range(6)])
    io.write(runs / "drives" / "sine.h5", TimeHistory(legs, fs, [Channel(c, "m") for c in rig.drive_names]))
    return target


def _cpu_seconds(pids: list[int]) -> float:
    """User + system CPU time of these processes, s (Linux ``/proc``; 0 for one that is gone)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (the browser's processes below its driver)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += children.get(p, [])
    return out


def _send(d: Any, op: str, args: dict[str, Any] | None = None) -> dict[str, Any]:
    out: dict[str, Any] = d.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "window.shakerlabConsole.send(arguments[0], arguments[1]).then("
        "r => done({ok: true, result: r}), e => done({ok: false, message: e.message}));", op, args or {})
    if not out["ok"]:
        raise RuntimeError(f"console refused {op}: {out['message']}")
    return out


def _page(d: Any, url: str) -> None:
    from shakerlab.console.browser import wait_for

    d.get(url + "?name=bench")
    wait_for(lambda: d.execute_script("return window.shakerlabConsole.stats.received") > 0, 30, "telemetry")
    _send(d, "control", {"take": True})


def _rig_state(d: Any) -> str:
    return str(d.execute_script("return document.querySelector('[data-rig-state]').dataset.rigState"))


def _job(d: Any) -> dict[str, Any]:
    return dict(d.execute_script("return window.shakerlabConsole.job") or {})


def bench_console(quick: bool = False) -> dict[str, Any]:
    from shakerlab import rig as rigmod
    from shakerlab.console.browser import ConsoleProcess, chromium, wait_for
    from shakerlab.drivers import open_backend
    from shakerlab.workflow import Session, make_options, replicate, validate

    rig = rigmod.load()
    play_seconds = 12.0 if quick else 40.0
    pairs = 3 if quick else 6
    out: dict[str, Any] = {}
    load_before = _loadavg()
    with tempfile.TemporaryDirectory(prefix="shakerlab-bench-console-") as tmp:
        folder = Path(tmp)
        runs = folder / "runs"
        target = _write_inputs(runs, rig, play_seconds)
        browser = chromium()
        try:
            # ---------------------------------------------------------- live telemetry
            (folder / "rt").mkdir()
            rt = ConsoleProcess(folder / "rt", "--runs", str(runs), "--realtime")
            try:
                _page(browser, rt.url)
                _send(browser, "play", {"drive": "drives/sine.h5"})
                wait_for(lambda: _rig_state(browser) == "playing", 30, "the play")
                time.sleep(1.5)
                browser.execute_script("const s = window.shakerlabConsole.stats;"
                                       "s.received = 0; s.latencies = []; s.lastTime = null;")
                t0 = time.monotonic()
                time.sleep(play_seconds - 3.0)
                stats = browser.execute_script("return window.shakerlabConsole.stats")
                elapsed = time.monotonic() - t0
                state = _rig_state(browser)
            finally:
                rt.stop()
            lat = np.asarray(stats["latencies"], dtype=float)
            rate = stats["received"] / elapsed
            p95 = float(np.percentile(lat, 95)) if lat.size else float("nan")
            out["telemetry updates reaching the page (paced play)"] = {
                "value": rate, "unit": "1/s", "goal": ">= 10", "ok": bool(rate >= 10 and state == "playing")}
            out["rig -> page latency p95 (loopback)"] = {"value": p95, "unit": "ms", "goal": "<= 250",
                                                         "ok": bool(p95 <= 250)}
            out["rig -> page latency median / max"] = {
                "value": f"{np.median(lat):.1f} / {np.max(lat):.1f}" if lat.size else "-", "unit": "ms"}
            out["_latency_samples"] = int(lat.size)

            # ---------------------------------------------------------- replication overhead
            (folder / "sim").mkdir()
            con = ConsoleProcess(folder / "sim", "--runs", str(runs))
            options = make_options(max_iterations=3, phase_seed=0, band=(2.0, 20.0))
            from dataclasses import replace

            options = replace(options, identification=replace(options.identification, period=1024,
                                                              n_realisations=2, steps=1))
            with_console: list[float] = []
            without: list[float] = []
            cpu_with: list[float] = []
            cpu_without: list[float] = []

            def plain(k: int) -> float:
                backend = open_backend("sim", rig, supervised=True, seed=0)
                session = Session(rig=rig, backend=backend, target=target, options=options)
                rep = validate(session)
                c0 = time.process_time()
                with backend:
                    outcome = replicate(session, folder / f"plain-{k}.h5", rep=rep)
                cpu_without.append(time.process_time() - c0)
                return float(outcome.timings["total"])

            def console() -> float:
                pids = [con.pid, *_descendants(browser.service.process.pid)]
                c0 = _cpu_seconds(pids)
                job = _send(browser, "replicate", REPLICATE_ARGS)["result"]["job"]
                wait_for(lambda: _job(browser).get("id") == job and _job(browser).get("state") not in
                         ("queued", "running"), 600, "the console's replication", interval=0.2)
                cpu_with.append(_cpu_seconds(pids) - c0)
                j = _job(browser)
                if j["state"] != "done":
                    raise RuntimeError(f"the console's replication ended {j['state']}: {j.get('message')}")
                # the job's report is written in the background after it: let it finish, so that
                # it does not take its CPU from the next replication (of either kind)
                wait_for(lambda: (runs / str(j["folder"]) / "report" / "index.html").is_file(), 600,
                         "the console's report", interval=0.2)
                return float(j["timings"]["total"])

            try:
                _page(browser, con.url)
                plain(-1)          # compile and load everything once on both sides (not counted)
                console()
                for k in range(pairs):
                    if k % 2:
                        with_console.append(console())
                        without.append(plain(k))
                    else:
                        without.append(plain(k))
                        with_console.append(console())
            finally:
                con.stop()
        finally:
            browser.quit()
    # the best run of each (the least disturbed by other load, as :func:`shakerlab.benchmark.best_of`)
    best_with, best_without = min(with_console), min(without)
    extra = 100.0 * (best_with / best_without - 1.0)
    med_with, med_without = float(np.median(with_console)), float(np.median(without))
    out["replication with the console attached, longer than without (best runs)"] = {
        "value": extra, "unit": "%", "goal": "<= 5", "ok": bool(extra <= 5.0)}
    out["replication without / with the console, best run"] = {
        "value": f"{best_without:.2f} / {best_with:.2f} ({pairs} each)", "unit": "s"}
    out["replication without / with the console, median (longer by)"] = {
        "value": f"{med_without:.2f} / {med_with:.2f} ({100.0 * (med_with / med_without - 1.0):+.1f} %)",
        "unit": "s"}
    cw, co = float(np.median(cpu_with[1:])), float(np.median(cpu_without[1:]))
    out["replication CPU time without / with the console (its process and the browser's), median"] = {
        "value": f"{co:.2f} / {cw:.2f} ({100.0 * (cw / co - 1.0):+.1f} %)", "unit": "s"}
    out["load average before / after"] = {"value": f"{load_before} / {_loadavg()}"}
    out["_runs_s"] = {"with_console": with_console, "without": without, "cpu_with_console": cpu_with[1:],
                      "cpu_without": cpu_without[1:]}
    out["_cpu_count"] = os.cpu_count()
    return out
