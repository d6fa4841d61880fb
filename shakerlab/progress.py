"""Progress reports of long jobs: one sink class for the workflow, the evaluation and the CLI.

The default :class:`Progress` does nothing (tests, JSON-only runs); the CLI's is a rich
progress bar with the live error per channel (:class:`shakerlab.cli.console.RichProgress`)
or plain lines on stderr.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shakerlab.twr.iteration import IterationResult

__all__ = ["Progress"]


class Progress:
    """Progress sink: the default does nothing (tests, JSON-only runs)."""

    def stage(self, text: str) -> None:
        """A new step begins."""

    def play(self, label: str, total: int) -> Callable[[int, int], None]:
        """Start a play of ``total`` samples; returns the per-block callback."""
        return lambda done, total: None

    def end_play(self) -> None:
        """The current play finished."""

    def iteration(self, result: IterationResult) -> None:
        """An iteration was played and saved."""
