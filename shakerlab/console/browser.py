"""The console under automation: a ``shakerlab console`` process and a headless Chromium.

Used by the browser tests and ``shakerlab bench --only console``; :class:`ConsoleThread`
serves a console from a thread of the calling process. Chromium is Debian's
``chromium`` and ``chromium-driver`` (``/usr/bin/chromium``, ``/usr/bin/chromedriver``;
``SHAKERLAB_CHROMIUM`` / ``SHAKERLAB_CHROMEDRIVER`` name others) driven by Selenium with
the driver's path given, so Selenium Manager downloads nothing; the flags keep the
browser off the network (a closed network refuses its background connections).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

CHROMIUM = os.environ.get("SHAKERLAB_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("SHAKERLAB_CHROMEDRIVER", "/usr/bin/chromedriver")
#: flags without which the browser reaches for the network (refused on a closed network)
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--window-size=1400,1000")


class ConsoleProcess:
    """``shakerlab console ARGS --http 127.0.0.1:0 --json F`` until :meth:`stop` (SIGTERM).

    With ``wait=False`` the process is started and :meth:`wait_ready` waits for it (several
    consoles then load their modules at once).
    """

    def __init__(self, folder: Path, *args: str, timeout: float = 120.0, wait: bool = True) -> None:
        self.folder = folder
        self._info = folder / "console.json"
        self._info.unlink(missing_ok=True)
        self.log = open(folder / "console.log", "w")  # noqa: SIM115 - closed in stop()
        cmd = [sys.executable, "-m", "shakerlab", "console", "--http", "127.0.0.1:0", "--json", str(self._info),
               *args]
        self.proc = subprocess.Popen(cmd, cwd=folder, stdout=self.log, stderr=subprocess.STDOUT)
        self._deadline = time.monotonic() + timeout
        self.url = ""
        self.pid = 0
        if wait:
            self.wait_ready()

    def wait_ready(self) -> ConsoleProcess:
        """Wait until the console listens; ``url`` and ``pid`` are then its ``--json``."""
        while not self._info.exists():
            if self.proc.poll() is not None or time.monotonic() > self._deadline:
                self.stop()
                raise RuntimeError(f"console did not start: {(self.folder / 'console.log').read_text()}")
            time.sleep(0.1)
        data = json.loads(self._info.read_text())
        self.url = data["url"]
        self.pid = data["pid"]
        if self.pid != self.proc.pid:
            self.stop()
            raise RuntimeError(f"--json gave pid {self.pid}, the process is {self.proc.pid}")
        return self

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self.log.close()
        return self.proc.returncode


class ConsoleThread:
    """A console served from a thread of this process (the same :class:`~shakerlab.console.app.ConsoleServer`
    as ``shakerlab console``), for tests that need no process of its own; a context manager.

    Args:
        rig: the rig definition.
        runs: the runs folder.
        backend, config: the backend and its options (:class:`~shakerlab.console.session.ConsoleSession`).
    """

    def __init__(self, rig: Any, runs: Path, *, backend: str = "sim", config: dict[str, Any] | None = None,
                 timeout: float = 60.0) -> None:
        import threading

        from shakerlab.console.app import ConsoleServer
        from shakerlab.console.session import ConsoleSession

        self.folder = Path(runs).parent
        self.session = ConsoleSession(rig, backend=backend, config=config, runs=runs)
        self.server = ConsoleServer(self.session, http="127.0.0.1:0")
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="shakerlab-console-test", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.ready.wait(0.1):
            if not self._thread.is_alive() or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"console did not start: {self.error!r}")
        self.url: str = self.server.url

    def _main(self) -> None:
        try:
            self.server.serve()
        except BaseException as exc:  # noqa: BLE001 - kept for the caller
            self.error = exc

    def stop(self) -> None:
        self.server.request_stop()
        self._thread.join(30)
        if self._thread.is_alive():
            raise RuntimeError("the console thread did not stop")
        if self.error is not None:
            raise self.error

    def __enter__(self) -> ConsoleThread:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def chromium(width: int = 1400, height: int = 1000) -> Any:
    """A headless Chromium driven by Selenium with a fresh profile (quit it when done)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--window-size={width},{height}")
    opts.add_argument(f"--user-data-dir={tempfile.mkdtemp(prefix='shakerlab-chromium-')}")
    return webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)


def wait_for(predicate: Any, timeout: float, what: str, interval: float = 0.05) -> Any:
    """Poll ``predicate()`` until it returns something truthy; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)
