"""A closed standard output (``pnpcam … | head -1``) stops a command quietly: exit 141, no
traceback, no error message (README's exit codes).  Run as the console command is, in a
subprocess whose standard output is a real pipe with no reader left."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pnpcam.cli.group import EXIT_STDOUT_CLOSED

ROOT = Path(__file__).resolve().parents[1]


def _into_closed_pipe(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[bytes]:
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written, as after `head -1` exits
    try:
        return subprocess.run([sys.executable, "-m", "pnpcam", *args], stdout=w, stderr=subprocess.PIPE,
                              cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120, check=False)
    finally:
        os.close(w)


@pytest.mark.parametrize(("args", "last_err_line"), [
    (("plan", "cube", "stairs", "-q", "-o", "-"), "planner time:"),  # the plan on stdout (pnpcam.outputs), the summary on stderr
    (("plan", "cube", "stairs", "-q", "--pairs"), None),  # the summary on stdout (click.echo): nothing on stderr
])
def test_a_closed_stdout_stops_quietly(tmp_path: Path, args: tuple[str, ...], last_err_line: str | None):
    p = _into_closed_pipe(tmp_path, *args)
    err = p.stderr.decode()
    assert p.returncode == EXIT_STDOUT_CLOSED == 141, err
    assert "Traceback" not in err and "error" not in err.lower() and "Broken pipe" not in err, err
    if last_err_line is None:
        assert err == ""
    else:
        assert err.splitlines()[-1].startswith(last_err_line), err


def test_an_open_stdout_is_written(tmp_path: Path):
    r, w = os.pipe()
    p = subprocess.Popen([sys.executable, "-m", "pnpcam", "plan", "cube", "stairs", "-q", "-o", "-"], stdout=w,
                         stderr=subprocess.DEVNULL, cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        data = fh.read()
    assert p.wait(timeout=120) == 0 and data.startswith(b'{"format":"pnpcam.plan/1"')
