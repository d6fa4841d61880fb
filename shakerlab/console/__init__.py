"""The operator console (``shakerlab console``): the rig and the replication, live in the browser.

* :mod:`shakerlab.console.session` -- the rig (owned through the safety supervisor, or a rig
  server's) and the jobs that run on it; the live state the page shows;
* :mod:`shakerlab.console.protocol` -- the WebSocket messages a page may send, checked;
* :mod:`shakerlab.console.app` -- the web app (Starlette on uvicorn): the page, the
  WebSocket, reports and uploads, control among pages, the token and origin checks;
* :mod:`shakerlab.console.runs` -- the runs folder (targets, drives, finished runs);
* ``static/`` -- the page (plain HTML and JavaScript; uPlot in ``static/vendor`` with its
  licence): it loads nothing from the network.

Testability convention (for the tests and for users' own automation): the state element
carries ``data-rig-state`` (the :class:`~shakerlab.drivers.base.RigState` value); the leg
readouts ``data-leg="1"`` .. ``"6"`` (text: mm, attribute ``data-value-mm``); one element's
``data-telemetry-seq`` changes with every telemetry update; the buttons carry
``data-action="replicate" | "identify" | "iterate" | "play" | "abort" | "estop" | "reset"``;
each row of the iteration table ``data-iteration="k"``.
"""

from shakerlab.console.session import ConsoleError, ConsoleSession

__all__ = ["ConsoleError", "ConsoleSession"]
