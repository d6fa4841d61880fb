"""What the workflow commands print: the progress sink and the indicator tables.

On a terminal, every play shows a live progress bar and the tables fit the window. Off
a terminal (a file, a pipe, a CI log), progress is one plain line per stage and per play
and nothing is ever cut: lines are not wrapped and table cells print every number whole,
so the log of a run holds the numbers.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

from shakerlab.progress import Progress

#: console width off a terminal: wide enough that no table is squeezed
LOG_WIDTH = 1000


def make_console(*, stderr: bool = True, quiet: bool = False) -> Any:
    """A rich console on stdout/stderr: the terminal's width on a terminal, else unwrapped."""
    from rich.console import Console

    console = Console(stderr=stderr, quiet=quiet)
    if not console.is_terminal:
        console = Console(stderr=stderr, quiet=quiet, width=LOG_WIDTH, soft_wrap=True)
    return console


class RichProgress(Progress):
    """Progress of a replication: a bar for every play (a plain line off a terminal) and
    the live true RMS error ratio per channel after each iteration."""

    def __init__(self, quiet: bool = False) -> None:
        self.console = make_console(quiet=quiet)
        self.live = bool(self.console.is_terminal)
        self._bar: Any = None
        self._task: Any = None
        self._play: tuple[str, int, float] | None = None

    def stage(self, text: str) -> None:
        self.console.print(f"[bold]{text}[/bold]")

    def play(self, label: str, total: int) -> Callable[[int, int], None]:
        self._play = (label, total, time.perf_counter())
        if not self.live:
            return lambda done, total: None
        from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
        from rich.progress import Progress as Bar

        self._bar = Bar(TextColumn(f"  {label}"), BarColumn(), TextColumn("{task.percentage:>5.1f} %"),
                        TimeElapsedColumn(), console=self.console, transient=True)
        self._bar.start()
        self._task = self._bar.add_task(label, total=total)

        def callback(done: int, total: int) -> None:
            self._bar.update(self._task, completed=done)

        return callback

    def end_play(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        if self._play is not None and not self.live:
            label, total, t0 = self._play
            self.console.print(f"  {label}: {total} samples in {time.perf_counter() - t0:.1f} s")
        self._play = None

    def iteration(self, result: Any) -> None:
        ind = result.indicators
        cells = "  ".join(f"{n} {v:.4f}" for n, v in zip(ind.names, ind.rms_ratio, strict=True))
        flag = f"  ({result.status})" if result.status else ""
        from shakerlab.twr.records import worst_model_error

        worst = worst_model_error(getattr(result, "model_error", None))
        missed = f"; model error {worst[1]:.2f} ({worst[0]})" if worst else ""
        self.console.print(f"  iteration {result.iteration}: true RMS error ratio  {cells}{missed}{flag}")


#: the columns of the indicator tables: (header, row key, format)
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("RMS err", "rms_error_ratio", ".4f"),
    ("energy 7.3", "energy_error_ratio", ".4g"),
    ("resp RMS", "rms_response_ratio", ".4f"),
    ("resp en. 7.4", "response_energy_ratio", ".4f"),
    ("aw tgt", "weighted_rms_target", ".4g"),
    ("aw resp", "weighted_rms_response", ".4g"),
    ("VDV tgt", "vdv_target", ".4g"),
    ("VDV resp", "vdv_response", ".4g"),
)

LEGEND = ("RMS err = true RMS error ratio sqrt(sum e^2/sum t^2); energy 7.3 = sum e^2/sum t^2 (thesis "
          "eq. 7.3); resp RMS = sqrt(sum r^2/sum t^2); resp en. 7.4 = sum r^2/sum t^2 (eq. 7.4); aw = "
          "weighted RMS (m/s^2, rad/s^2); VDV in m/s^1.75 over the record; error mostly in = the band "
          "holding most of the error energy, its share, and the target's share of that band (an error "
          "where the target has almost nothing is motion the rig makes of its own); target and "
          "response band-limited alike.")


def print_indicator_tables(console: Any, tables: Sequence[tuple[str, Sequence[dict[str, Any]]]],
                           band: Sequence[float], tolerance: float | None = None) -> None:
    """One table per ``(title, rows)`` (rows of :func:`shakerlab.compare.indicator_rows`) and
    the legend; with ``tolerance`` the RMS error is green within it, red above."""
    from rich.table import Table

    lo, hi = band
    for title, rows in tables:
        t = Table(title=f"{title}, band {lo:g}-{hi:g} Hz")
        t.add_column("", justify="right", overflow="fold")
        for header, _key, _fmt in COLUMNS:
            t.add_column(header, justify="right", overflow="fold")
        located = any("error_band" in r for r in rows)
        if located:
            t.add_column("error mostly in", justify="right", overflow="fold")
        for r in rows:
            cells = [format(r[k], f) if k in r else "-" for _h, k, f in COLUMNS]
            if located:
                cells.append(f"{r['error_band']} {100 * r['error_band_share']:.0f} % "
                             f"(tgt {100 * r['error_band_target_share']:.1f} %)" if "error_band" in r else "-")
            if tolerance is not None:
                colour = "green" if r["rms_error_ratio"] <= tolerance else "red"
                cells[0] = f"[{colour}]{cells[0]}[/]"
            t.add_row(r["name"], *cells)
        console.print(t)
    console.print(LEGEND)
