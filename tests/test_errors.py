"""``errors.one_line``: the one rule by which the CLI, the batch catalogue and the report put an
exception on one line."""

from __future__ import annotations

from shakerlab.cli import cli_spelling
from shakerlab.errors import Fix, SignalError, one_line


def test_a_shakerlab_error_names_its_fix_in_the_interface_s_words() -> None:
    exc = SignalError("IX.rsp: 1000 Hz,\n  the rig runs at 800 Hz", fix=Fix("resample", True, "resample it"))
    assert one_line(exc) == "IX.rsp: 1000 Hz, the rig runs at 800 Hz (resample it, or pass resample=True)"
    assert one_line(exc, cli_spelling) == "IX.rsp: 1000 Hz, the rig runs at 800 Hz (resample it, or pass --resample)"


def test_an_os_error_is_file_and_reason_and_anything_else_says_its_type() -> None:
    assert one_line(FileNotFoundError(2, "No such file or directory", "IX.rsp")) == "IX.rsp: No such file or directory"
    assert one_line(PermissionError(13, "Permission denied")) == "Permission denied"
    assert one_line(ValueError("bad\n\tvalue")) == "ValueError: bad value"
    assert one_line(KeyError()) == "KeyError:"
