"""Progress bars: plain lines per few percent when the output is not a terminal, tqdm when it is."""

from __future__ import annotations

import io

from uptor_sim.progress import progress


def test_a_log_gets_one_line_per_ten_percent() -> None:
    stream = io.StringIO()
    assert list(progress(range(50), desc="cmu", unit="file", stream=stream)) == list(range(50))
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in stream.getvalue()
    assert lines[0].startswith("cmu: 10% (5/50 files)") and lines[-1].startswith("cmu: 100% (50/50 files)")


def test_manual_byte_updates_are_shown_in_units() -> None:
    stream = io.StringIO()
    with progress(total=4_000_000, desc="bandai", unit="B", stream=stream) as bar:
        for _ in range(4):
            bar.update(1_000_000)
    lines = stream.getvalue().splitlines()
    assert lines[-1].startswith("bandai: 100% (4.0 MB of 4.0 MB)") and len(lines) == 4


def test_disabled_is_silent_and_a_terminal_gets_tqdm() -> None:
    quiet = io.StringIO()
    assert sum(progress(range(5), enabled=False, stream=quiet)) == 10 and quiet.getvalue() == ""

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    terminal = Terminal()
    assert sum(progress(range(5), desc="tty", stream=terminal)) == 10
    assert "\r" in terminal.getvalue() and "tty: 100%" in terminal.getvalue()
