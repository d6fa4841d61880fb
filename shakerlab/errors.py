"""One exception tree for the whole package.

Every error shakerlab raises on purpose derives from :class:`ShakerlabError`; the
classes also subclass the matching built-in (``ValueError``, ``TimeoutError``, ...)
so that generic handlers keep working. The CLI turns any ``ShakerlabError`` into one
line on stderr and a non-zero exit.

An error that one option of the call would fix carries it as a :class:`Fix` (the
keyword argument and its value), so that every interface says it in its own words: the
API message reads ``(resample it, or pass resample=True)``, the CLI's
``(resample it, or pass --resample)`` (:meth:`ShakerlabError.explain`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class Fix:
    """The keyword argument (API option) that fixes an error.

    Attributes:
        option: the keyword, e.g. ``"resample"`` (a :class:`~shakerlab.twr.iteration.ReplicationOptions` field).
        value: the value that fixes it (``True`` for a switch); an upper-case string is a
            placeholder (``"HZ"``: some number of hertz).
        alternative: what else fixes it, in plain words (``"resample it"``), or ``""``.
    """

    option: str
    value: object = True
    alternative: str = ""

    def words(self, spell: Callable[[str, object], str | None] | None = None) -> str:
        """``"<alternative>, or pass <option>"``. ``spell(option, value)`` gives an interface's
        own spelling of the option; None from it means the interface has no such option,
        and only the alternative is said (the API's ``option=value`` when there is none)."""
        api = f"{self.option}={self.value if _placeholder(self.value) else repr(self.value)}"
        how = api if spell is None else spell(self.option, self.value)
        if how is None:
            if self.alternative:
                return self.alternative
            how = api
        return f"{self.alternative}, or pass {how}" if self.alternative else f"pass {how}"


def _placeholder(value: object) -> bool:
    return isinstance(value, str) and value.isupper()


class ShakerlabError(Exception):
    """Root of every error raised by shakerlab.

    Args:
        args: the message (as for :class:`Exception`).
        fix: the option that fixes the error, when one does; ``str(error)`` names it in
            the API's words.
    """

    def __init__(self, *args: object, fix: Fix | None = None) -> None:
        super().__init__(*args)
        self.fix = fix

    def __str__(self) -> str:
        return self.explain()

    def explain(self, spell: Callable[[str, object], str | None] | None = None) -> str:
        """The message, with the fix spelled by ``spell`` (see :meth:`Fix.words`)."""
        text = super().__str__()
        return text if self.fix is None else f"{text} ({self.fix.words(spell)})"


def one_line(exc: BaseException, spell: Callable[[str, object], str | None] | None = None) -> str:
    """``exc`` as one line of text, for a status line, a log, a report note or a JSON field.

    A shakerlab error is its message with the fix spelled by ``spell`` (an interface's
    words, :meth:`ShakerlabError.explain`); an OS error is ``file: reason``; anything else
    is prefixed with its type, which then says what happened. Whitespace (a multi-line
    message) collapses to single spaces.
    """
    if isinstance(exc, ShakerlabError):
        text = exc.explain(spell)
    elif isinstance(exc, OSError) and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}" if exc.filename is not None else exc.strerror
    else:
        text = f"{type(exc).__name__}: {exc}"
    return " ".join(text.split()) or type(exc).__name__


class RigFileError(ShakerlabError, ValueError):
    """A rig definition file is missing, malformed or describes a non-physical rig."""


class SignalFileError(ShakerlabError, ValueError):
    """A time-history file cannot be read or written (corrupt, truncated, NaN, ...)."""


class SignalError(ShakerlabError, ValueError):
    """A time history is inconsistent with what is asked of it (channels, units, rate)."""


class KinematicsError(ShakerlabError, ValueError):
    """Forward kinematics did not converge, or a pose is outside the geometry's reach."""


class EnvelopeError(ShakerlabError, ValueError):
    """A drive or trajectory leaves the rig's envelope (stroke, velocity, acceleration)."""


class ReplicationError(ShakerlabError, RuntimeError):
    """The TWR engine cannot go on (bad target, diverged, unreachable)."""


class EvaluationError(ShakerlabError, ValueError):
    """A suspension evaluation cannot be set up (payload, mount design, cab model)."""
