"""What the workflow commands print off a terminal (logs, CI) and on one."""

from __future__ import annotations

import io
from contextlib import redirect_stderr

from shakerlab.cli.console import RichProgress, make_console, print_indicator_tables


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _rows() -> list[dict[str, float | str]]:
    return [{"name": "pitch", "unit": "rad/s^2", "rms_error_ratio": 0.016512345, "energy_error_ratio": 2.7271e-4,
             "rms_response_ratio": 0.99971, "response_energy_ratio": 0.99942, "weighted_rms_target": 0.0869123,
             "weighted_rms_response": 0.0868761, "vdv_target": 1234.5678, "vdv_response": 0.000123456},
            {"name": "z", "unit": "m/s^2", "rms_error_ratio": 0.0296, "energy_error_ratio": 8.7616e-6,
             "rms_response_ratio": 1.0000, "response_energy_ratio": 1.0001}]


def test_off_a_terminal_progress_is_one_plain_line_per_stage_and_play() -> None:
    log = io.StringIO()
    with redirect_stderr(log):
        progress = RichProgress()
        assert not progress.live
        progress.stage("identification")
        for k in range(3):
            callback = progress.play(f"play {k + 1}", 65536)
            for done in range(0, 65537, 4096):
                callback(done, 65536)
            progress.end_play()
        progress.stage("iteration")
    lines = log.getvalue().splitlines()
    assert lines[0] == "identification" and lines[-1] == "iteration"
    assert [ln.split(":")[0] for ln in lines[1:4]] == ["  play 1", "  play 2", "  play 3"]
    assert len(lines) == 5 and all("65536 samples in" in ln for ln in lines[1:4])
    assert "\x1b" not in log.getvalue()                      # no terminal control codes in a log


def test_off_a_terminal_tables_print_every_number_whole() -> None:
    log = io.StringIO()
    with redirect_stderr(log):
        console = make_console()
        print_indicator_tables(console, [("replication per DOF", _rows())], (0.3, 40.0), 0.05)
    text = log.getvalue()
    assert "…" not in text
    for cell in ("0.0165", "0.0002727", "8.762e-06", "0.9997", "0.9994", "0.08691", "0.08688", "1235",
                 "0.0001235", "0.0296"):
        assert cell in text, cell
    legend = [ln for ln in text.splitlines() if ln.startswith("RMS err = ")]
    assert len(legend) == 1 and legend[0].endswith("band-limited alike.")   # one line, not wrapped


def test_on_a_terminal_the_bars_are_live() -> None:
    tty = _Tty()
    with redirect_stderr(tty):
        progress = RichProgress()
        assert progress.live
        callback = progress.play("play 1", 1000)
        callback(500, 1000)
        progress.end_play()
    assert "play 1" in tty.getvalue()
