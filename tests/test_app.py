"""The application layer (:mod:`pnpcam.app`) is what the commands run: the README's library
example runs as written and gives the program bytes ``pnpcam build`` writes for the same job;
the requests refuse options that do not go together before any work."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from pnpcam.app import (
    BuildRequest,
    PlanRequest,
    StreamRequest,
    StructureOptions,
    VerifyRequest,
    build,
)
from pnpcam.cli import main
from pnpcam.errors import InputError, JobTooLarge, StreamError
from pnpcam.machine.profile import load_profile

README = Path(__file__).resolve().parents[1] / "README.md"


def _library_block() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Use it as a library", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_readme_example_writes_what_pnpcam_build_writes(tmp_path: Path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(_library_block(), str(README), "exec"), {"__name__": "readme_library"})
    said = capsys.readouterr().out
    m = re.search(r"(\w+): (\d+) moves, about \d+ min, verified: (\w+)", said)
    assert m is not None and int(m.group(2)) > 0 and m.group(3) == "True", said
    (tmp_path / "cli").mkdir()
    r = CliRunner().invoke(main, ["build", "wall", "pyramid", "--voxels", "300", "-q", "-o", str(tmp_path / "cli" / "job.gcode")])
    assert r.exit_code == 0, r.output
    program = (tmp_path / "job.gcode").read_bytes()
    assert program == (tmp_path / "cli" / "job.gcode").read_bytes() and program.startswith(b"(pnpcam")
    assert (tmp_path / "job.plan.json").read_bytes() == (tmp_path / "cli" / "job.plan.json").read_bytes()
    assert f"strategy {m.group(1)}:" in r.output  # the same strategy kept


def test_build_reports_a_job_too_large_with_its_notes():
    with pytest.raises(JobTooLarge) as exc:
        build(BuildRequest("wall", "pyramid", structure=StructureOptions(pitch_mm=2.0), verify=False))
    assert "--fit grbl-gantry" in str(exc.value)
    assert any("scaled by 5" in n for n in exc.value.notes), exc.value.notes


def test_requests_refuse_options_that_do_not_go_together(tmp_path: Path):
    with pytest.raises(InputError, match="--part-mm"):
        PlanRequest("wall", "pyramid", part_mm=-1.0)
    prof = load_profile("grbl-gantry")
    with pytest.raises(InputError, match="both --source and --dest"):
        VerifyRequest(tmp_path / "x.gcode", "", prof, source="wall")
    with pytest.raises(InputError, match="not both"):
        VerifyRequest(tmp_path / "x.gcode", "", prof, plan_path=tmp_path / "p.json", source="wall", dest="pyramid")
    with pytest.raises(StreamError, match="--held-part goes with --resume"):
        StreamRequest(held_part="placed")
    with pytest.raises(StreamError, match="--resume or --restart"):
        StreamRequest(resume=True, restart=True)
