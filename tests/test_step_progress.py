"""A STEP part on a terminal: a progress line from the start of the conversion, erased
before the table; a stopped conversion is one line that blames no one."""

from __future__ import annotations

import io
import re
import sys
from pathlib import Path

from o3dgrasp.cli import main
from o3dgrasp.sources import step as step_source

ROOT = Path(__file__).resolve().parents[1]
STEP = ROOT / "samples/parts/bent_bracket.step"
SMALL = ROOT / "samples/grippers/pad_small.toml"


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_slow_conversion_shows_a_line_that_counts_the_seconds(monkeypatch, tmp_path):
    # the child waits, then fails: the line runs from 0 s until the one-line error
    monkeypatch.setattr(step_source, "_CHILD", "import sys, time; time.sleep(3.2); sys.exit(3)")
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    rc = main(["grasp", str(STEP), "-g", str(SMALL), "--out", str(tmp_path / "g.json")])
    text = terminal.getvalue()
    assert rc == 2
    size = f"{round(STEP.stat().st_size / 1024)} kB"
    seconds = re.findall(
        rf"\r{re.escape(str(STEP))} \({size}\): converting the STEP file, (\d+) s", text
    )
    assert seconds[0] == "0" and {"1", "2"} <= set(seconds), text
    # erased before the error: the last line on the terminal is the error alone
    assert text.rstrip("\n").rsplit("\r", 1)[-1].startswith("o3dgrasp: error: ")
    assert "the STEP conversion failed (exit 3)" in text


def test_no_line_in_a_pipe_or_with_quiet(monkeypatch, tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["grasp", str(STEP), "-g", str(SMALL), "--pixel-size", "4", "--out", str(out)]) == 0
    assert "converting" not in capsys.readouterr().err
    terminal = _Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    assert (
        main(["-q", "grasp", str(STEP), "-g", str(SMALL), "--pixel-size", "4", "--out", str(out)])
        == 0
    )
    assert terminal.getvalue() == ""


def test_a_stopped_conversion_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(step_source, "_CHILD", "import time; time.sleep(30)")
    rc = main(
        [
            "grasp",
            str(STEP),
            "-g",
            str(SMALL),
            "--source-option",
            "timeout=1",
            "--out",
            str(tmp_path / "g.json"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert f"{STEP}: converting the STEP file took longer than 1 s" in err
    assert "hang" not in err and "hung" not in err
