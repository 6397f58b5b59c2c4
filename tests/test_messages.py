"""Inputs and messages (issue 21 §4): every case a user met gets its exit code and one first
line that names the file, key or option and says what to do.

One table (:data:`CASES`): each row is a command line run through click's CliRunner on
``pnpcam.cli:main`` (or a library call), its exit code (README: 0 ok, 2 usage, 3 bad input,
6 machine/dialect, 7 toolpath, 8 verification failed, 9 streaming) and a fragment of the
first message line: for exit 2 the line click starts with ``Error:``, for exit 8 the first
violation (``line N …``), for exit 0 the first ``warning:`` line, else ``pnpcam: error:``.
The files the rows need are made once per module (:func:`files`).  Below the table, the
integer options of every command and the numbers the messages print.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import click
import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from pnpcam.cli import main
from pnpcam.cli.common import MAX_CELLS_OPTION, MAX_INDEX_OPTION, exit_code
from pnpcam.errors import PnpcamError
from pnpcam.resources import data_dir

MACHINES = data_dir("machines")


def _box(size: tuple[float, float, float]) -> trimesh.Trimesh:
    b = trimesh.creation.box(size)
    b.apply_translation(np.asarray(size) / 2)
    return b


def bent_hole_box() -> trimesh.Trimesh:
    """A 50 mm box without two triangles of different faces that share an edge: a hole of 4
    edges bent over the box's edge (closing it by the other diagonal cuts a corner off)."""
    b = _box((50.0, 50.0, 50.0))
    a, c = next((int(a), int(c)) for a, c in b.face_adjacency
                if abs(float(b.face_normals[a] @ b.face_normals[c])) < 0.5)
    keep = np.ones(len(b.faces), dtype=bool)
    keep[[a, c]] = False
    return trimesh.Trimesh(b.vertices, b.faces[keep], process=False)


def write_infinite_box(path: Path) -> None:
    """A binary STL of the 50 mm box whose first vertex has x = +inf."""
    b = _box((50.0, 50.0, 50.0))
    tri = np.asarray(b.vertices, dtype=np.float32)[b.faces]  # (n, 3, 3)
    tri[np.asarray(b.faces) == 0, 0] = np.inf
    rec = np.zeros(len(tri), dtype=[("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["v"] = tri
    path.write_bytes(b"\0" * 80 + np.uint32(len(tri)).tobytes() + rec.tobytes())


def profile_variant(dst: Path, **subs: str) -> Path:
    """grbl-gantry.toml with the line of each key in ``subs`` replaced by its value."""
    out = []
    for line in (MACHINES / "grbl-gantry.toml").read_text().splitlines():
        key = line.split("=")[0].strip() if "=" in line else ""
        out.append(subs.get(key, line))
    dst.write_text("\n".join(out) + "\n")
    return dst


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    t = tmp_path_factory.mktemp("messages")
    f: dict[str, Path] = {"tmp": t}
    for name, mesh in (("box", _box((50.0, 50.0, 50.0))), ("bent", bent_hole_box()), ("tower_m", _box((2.0, 2.0, 8.0)))):
        f[name] = t / f"{name}.stl"
        mesh.export(str(f[name]))
    f["inf"] = t / "inf.stl"
    write_infinite_box(f["inf"])
    f["typo"] = profile_variant(t / "typo.toml", clearance_mm="clearence_mm = 240.0")
    f["dialect"] = profile_variant(t / "dialect.toml", dialect='dialect = "grbll"')
    f["lowclear"] = profile_variant(t / "lowclear.toml", clearance_mm="clearance_mm = 100.0",
                                    name='name = "lowclear"')
    f["selfy"] = t / "selfy.toml"
    f["selfy"].write_text('extends = "selfy"\n[machine]\nname = "selfy"\n')
    job = t / "job.gcode"
    r = CliRunner().invoke(main, ["build", "cube", "stairs", "-q", "-o", str(job)])
    assert r.exit_code == 0, r.output
    f["job"] = job
    text = job.read_text()
    lines = text.splitlines()
    n = next(i for i, x in enumerate(lines) if x.startswith("G1 ") and " F" in x)
    f["feed_line"] = Path(str(n + 1))
    f["negative_feed"] = t / "negfeed.gcode"
    f["negative_feed"].write_text("\n".join([*lines[:n], re.sub(r"F[\d.]+", "F-600", lines[n]), *lines[n + 1:]]) + "\n")
    (t / "negfeed.plan.json").write_text((t / "job.plan.json").read_text())
    f["headless"] = t / "headless.gcode"
    f["headless"].write_text("\n".join(lines[1:]) + "\n")
    (t / "headless.plan.json").write_text((t / "job.plan.json").read_text())
    return f


@dataclass(frozen=True)
class Case:
    """One row: ``argv`` (``{name}`` is replaced by ``files[name]``), or ``call`` (a library
    call given the files, returning the line to match); the exit code; a fragment of the first
    message line; fragments that must appear nowhere; extra environment."""

    id: str
    argv: tuple[str, ...] = ()
    code: int = 0
    first: str = ""
    absent: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)
    call: Callable[[dict[str, Path]], str] | None = None


def _read_mesh_str(f: dict[str, Path]) -> str:
    from pnpcam.voxel.io import read_mesh

    m = read_mesh(str(f["box"]))  # a str, as docs/library.md shows
    return f"{m.name}: {m.volume:.0f} mm³"


def _read_mesh_bent(f: dict[str, Path]) -> str:
    from pnpcam.voxel.io import read_mesh

    read_mesh(str(f["bent"]))
    return "read"


def _scene_overflow(f: dict[str, Path]) -> str:
    from pnpcam.plan.scene import SceneOptions, make_scene
    from pnpcam.voxel.grid import VoxelGrid

    g = VoxelGrid(np.ones((3, 3, 3), dtype=bool), 10.0, "g")
    make_scene(g, g, SceneOptions(z_max=2**62))
    return "made"


CASES = [
    # -- integer options bounded to what the arithmetic holds
    Case("z-max int64", ("plan", "cube", "stairs", "-q", "--z-max", str(2**63 - 1)), 2,
         "Invalid value for '--z-max': 9223372036854775807 is not in the range 0<=x<=2147483647"),
    Case("z-max 2**61", ("plan", "cube", "stairs", "-q", "--z-max", str(2**61)), 2,
         f"'--z-max': {2**61} is not in the range"),
    Case("z-max sum overflows", call=_scene_overflow, code=3, first="would overflow 64-bit integers; give a z_max from"),
    Case("voxels", ("plan", "cube", "stairs", "--voxels", str(2**41)), 2, "'--voxels'"),
    Case("max-cells", ("plan", "cube", "stairs", "--max-cells", str(2**41)), 2, "'--max-cells'"),
    Case("stock-gap", ("plan", "cube", "stairs", "--stock-gap", "-1"), 2, "'--stock-gap': -1 is not in the range"),
    Case("stock-row", ("plan", "cube", "stairs", "--stock-row", "0"), 2, "'--stock-row': 0 is not in the range"),
    Case("stock-layers", ("build", "cube", "stairs", "--stock-layers", str(2**31)), 2, "'--stock-layers'"),
    Case("seed", ("compare", "cube", "stairs", "--seed", str(2**63)), 2, "'--seed'"),
    Case("baud", ("stream", "{job}", "--port", "/nonexistent", "--baud", "0"), 2, "'--baud': 0 is not in the range"),
    Case("from-move", ("stream", "{job}", "--port", "/nonexistent", "--from-move", str(2**64)), 2, "'--from-move'"),
    # -- meshes
    Case("bent hole", ("plan", "{bent}", "{box}", "-q"), 3,
         "bent.stl: a hole of 4 open edges is not flat, so closing it is a guess that changes the enclosed volume "
         "by up to 10,416.7 mm³", absent=("overhang", "repaired")),
    Case("bent hole, library", call=_read_mesh_bent, code=3, first="not flat"),
    Case("infinite vertices", ("plan", "{inf}", "cube", "-q"), 3,
         "inf.stl: 4 vertices have NaN or infinite coordinates (first: vertex", absent=("RuntimeWarning",)),
    Case("read_mesh of a str", call=_read_mesh_str, code=0, first="box.stl: 125000 mm³"),
    # -- units, scale, fit
    Case("units on two samples", ("plan", "pyramid", "wall", "--units", "cm", "-q"), 3,
         "--units/--scale (×10) apply to mesh files given by path; pyramid and wall are bundled samples, in mm"),
    Case("fit fails", ("plan", "{tower_m}", "pyramid", "-q", "--units", "m", "--fit", "grbl-gantry", "-s", "opt"), 3,
         "--fit grbl-gantry: no pitch from", absent=("--voxels N, a smaller --pitch",)),
    # -- profiles and dialects
    Case("misspelt required key", ("machines", "show", "{typo}"), 6,
         "typo.toml: unknown key 'motion.clearence_mm' — did you mean 'clearance_mm'? "
         "(the required key 'motion.clearance_mm' is missing)"),
    Case("unknown dialect", ("build", "cube", "stairs", "-m", "{dialect}"), 6,
         "dialect.toml: key 'machine.dialect' names unknown dialect 'grbll'; known: grbl"),
    Case("extends itself", ("machines", "show", "{selfy}"), 6,
         "selfy.toml: key 'extends' names the profile itself ('selfy')", absent=("unknown machine",)),
    Case("fit suggestion", ("build", "wall", "pyramid", "-q", "-m", "{lowclear}", "-o", "{tmp}/low.gcode"), 7,
         "raise motion.clearance_mm in", absent=("--fit lowclear",)),
    Case("missing --machines-dir", ("machines", "--machines-dir", "{tmp}/nope"), 6,
         "--machines-dir", absent=("grbl-gantry ",)),
    Case("missing PNPCAM_MACHINES_DIR", ("build", "cube", "stairs", "-o", "{tmp}/env.gcode"), 6,
         "PNPCAM_MACHINES_DIR names", env={"PNPCAM_MACHINES_DIR": "{tmp}/nope-env"}),
    # -- programs and streaming
    Case("negative feed", ("verify", "{negative_feed}"), 8, "F-600: a feed rate must be positive",
         absent=("before any feed rate",)),
    Case("stream timeout", ("stream", "{job}", "--port", "/nonexistent", "--timeout", "-1"), 2,
         "'--timeout': -1.0 is not in the range x>0"),
    Case("marlin check", ("stream", "{job}", "--port", "/nonexistent", "-m", "marlin-xyz", "--check"), 9,
         "--check: machine marlin-xyz (Marlin", absent=("checking",)),
    Case("program without header", ("verify", "{headless}"), 0,
         "names no machine (its first line is not a pnpcam header); assuming the default machine grbl-gantry"),
]

_FIRST = {2: "Error:", 8: "line ", 0: "warning:"}


def _fill(s: str, f: dict[str, Path]) -> str:
    return re.sub(r"\{(\w+)\}", lambda m: str(f[m.group(1)]), s)


def _outcome(case: Case, f: dict[str, Path], monkeypatch: pytest.MonkeyPatch) -> tuple[int, str, str]:
    """``(exit code, first message line, everything printed)``."""
    for k, v in case.env.items():
        monkeypatch.setenv(k, _fill(v, f))
    if case.call is not None:
        try:
            line = case.call(f)
        except PnpcamError as exc:
            return exit_code(exc), str(exc), str(exc)
        return 0, line, line
    r = CliRunner().invoke(main, [_fill(a, f) for a in case.argv])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    prefix = _FIRST.get(r.exit_code, "pnpcam: error:")
    lines = [x for x in r.output.splitlines() if x.startswith(prefix)]
    return r.exit_code, (lines[0] if lines else ""), r.output


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_message(case: Case, files: dict[str, Path], monkeypatch: pytest.MonkeyPatch):
    code, first, everything = _outcome(case, files, monkeypatch)
    assert code == case.code, everything
    assert _fill(case.first, files) in first, everything
    for bad in case.absent:
        assert _fill(bad, files) not in everything, everything


def test_fit_suggestion_names_the_profile_as_given(files: dict[str, Path]):
    r = CliRunner().invoke(main, ["build", "wall", "pyramid", "-q", "-m", str(files["lowclear"]),
                                  "-o", str(files["tmp"] / "low.gcode")])
    assert r.exit_code == 7 and f"--fit {files['lowclear']}" in r.output
    # and that suggestion works
    r = CliRunner().invoke(main, ["build", "wall", "pyramid", "-q", "-m", str(files["lowclear"]), "-s", "opt",
                                  "--fit", str(files["lowclear"]), "-o", str(files["tmp"] / "low.gcode")])
    assert r.exit_code == 0, r.output


# ------------------------------------------------------------------ integer options


def _commands(group: click.Group, ctx: click.Context) -> list[click.Command]:
    out: list[click.Command] = []
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        assert cmd is not None
        out.append(cmd)
        if isinstance(cmd, click.Group):
            out += _commands(cmd, ctx)
    return out


def test_every_integer_option_is_bounded():
    """No option of any command takes an unbounded integer: each is an IntRange with both ends
    within what the arithmetic holds (cells ≤ 2⁴⁰, layers and rows ≤ int32, the rest int64)."""
    ctx = click.Context(main)
    seen = []
    for cmd in _commands(main, ctx):
        for p in cmd.params:
            if isinstance(p.type, click.types.IntParamType):
                seen.append(f"{cmd.name} {p.name}")
                assert isinstance(p.type, click.IntRange), f"{cmd.name} --{p.name}: unbounded int"
                assert p.type.min is not None and p.type.max is not None, f"{cmd.name} --{p.name}"
                assert p.type.max <= 2**63 - 1, f"{cmd.name} --{p.name}"
    assert {"plan z_max", "build voxels", "compare seed", "stream baud", "preview n_frames"} <= set(seen)


def test_the_largest_z_max_gives_a_positive_cost():
    r = CliRunner().invoke(main, ["plan", "cube", "stairs", "-q", "--z-max", str(MAX_INDEX_OPTION)])
    assert r.exit_code == 0, r.output
    m = re.search(r"cost (\d+) \(lower bound (\d+),", r.output)
    assert m is not None, r.output
    cost, bound = int(m.group(1)), int(m.group(2))
    assert 0 < bound <= cost < 2**63
    assert MAX_CELLS_OPTION ** 3 > 2**63  # why the cell options are bounded below int64's cube root


# --------------------------------------------------------------- what the notes print


def test_units_apply_to_files_by_path_not_to_samples(files: dict[str, Path], tmp_path: Path):
    cm = tmp_path / "box_cm.stl"
    _box((5.0, 5.0, 5.0)).export(str(cm))
    r = CliRunner().invoke(main, ["plan", str(cm), "pyramid", "-q", "--units", "cm", "-s", "opt"])
    assert r.exit_code == 0, r.output
    src = next(x for x in r.output.splitlines() if x.startswith("source box_cm.stl: mesh"))
    dst = next(x for x in r.output.splitlines() if x.startswith("destination pyramid.stl: mesh"))
    assert "50 × 50 × 50 mm (×10 from the file's units)" in src
    assert "238.5 × 238.5 × 124.2 mm (a bundled sample, in mm" in dst and "×10" not in dst


def test_scaled_by_is_relative_to_the_printed_size(files: dict[str, Path], tmp_path: Path):
    other = tmp_path / "short_m.stl"
    _box((2.0, 2.0, 3.0)).export(str(other))
    r = CliRunner().invoke(main, ["plan", str(files["tower_m"]), str(other), "-q", "--units", "m",
                                  "--fit", "grbl-gantry", "-s", "opt"])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.startswith("source tower_m.stl: mesh"))
    m = re.search(r"mesh ([\d.]+) × ([\d.]+) × ([\d.]+) mm .*pitch ([\d.]+) mm .*scaled by ([\d.e-]+) "
                  r"\(([\d.]+) × ([\d.]+) × ([\d.]+) mm\)", line)
    assert m is not None, line
    size = np.array([float(m.group(i)) for i in (1, 2, 3)])
    pitch, factor = float(m.group(4)), float(m.group(5))
    built = np.array([float(m.group(i)) for i in (6, 7, 8)])
    assert factor == pytest.approx(10.0 / pitch, rel=1e-3)  # part / pitch, not ×1000 as well
    assert np.all(np.abs(size * factor - built) <= 10.0)  # within one part of the printed size × factor
