"""Every input a user brings either works or gets one clear sentence (issue 9).

A corpus of meshes the test makes itself — seamed, non-manifold, soup, NaN, inverted, huge,
tiny, below the floor, multi-body, holed, not a mesh at all — each run through ``pnpcam
plan`` with its expected exit code and message fragment; the size guards for every file
type; the scale options; output and plan-file hygiene.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import trimesh
from click.testing import CliRunner

from pnpcam.cli import main
from pnpcam.errors import VoxelizeError
from pnpcam.pipeline import LoadOptions, check_scene_size, load_pair
from pnpcam.plan.scene import SceneOptions
from pnpcam.voxel.grid import VoxelGrid


def run(*args: str):
    return CliRunner().invoke(main, list(args))


def box(size: float = 50.0, at: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    b = trimesh.creation.box((size, size, size))
    b.apply_translation(np.asarray(at) + size / 2)
    return b


def seamed_obj(path: Path, texture: bool) -> None:
    """A closed 50 mm cube whose vertices are split per face, as UV-mapped exports are."""
    b = box()
    lines = ["mtllib box.mtl", "usemtl skin"] if texture else []
    n = 0
    for f in b.faces:
        for v in b.vertices[f]:
            lines.append(f"v {v[0]} {v[1]} {v[2]}")
        lines += ["vt 0 0", "vt 1 0", "vt 0 1"]
        lines.append(f"f {n + 1}/{n + 1} {n + 2}/{n + 2} {n + 3}/{n + 3}")
        n += 3
    path.write_text("\n".join(lines) + "\n")
    if texture:
        from PIL import Image

        Image.new("RGB", (4, 4), (200, 30, 30)).save(path.parent / "skin.png")
        (path.parent / "box.mtl").write_text("newmtl skin\nmap_Kd skin.png\n")


def write(tmp: Path, name: str, mesh: trimesh.Trimesh) -> Path:
    p = tmp / name
    mesh.export(str(p))
    return p


def non_manifold(tmp: Path) -> Path:
    a, b = box(), box(at=(50.0, 50.0, 0.0))  # two cubes touching along one vertical edge
    return write(tmp, "pair.stl", trimesh.util.concatenate([a, b]))


def soup(tmp: Path) -> Path:
    rng = np.random.default_rng(1)
    tris = rng.uniform(0, 100, (60, 3, 3))
    m = trimesh.Trimesh(tris.reshape(-1, 3), np.arange(180).reshape(-1, 3), process=False)
    return write(tmp, "soup.stl", m)


def nan_vertex(tmp: Path) -> Path:
    b = box()
    v = b.vertices.copy()
    v[3] = np.nan
    lines = [f"v {x} {y} {z}" for x, y, z in v] + [f"f {a + 1} {c + 1} {d + 1}" for a, c, d in b.faces]
    p = tmp / "nan.obj"
    p.write_text("\n".join(lines) + "\n")
    return p


def inverted(tmp: Path) -> Path:
    b = box()
    b.invert()
    return write(tmp, "inside_out.stl", b)


def holed(tmp: Path) -> Path:
    b = box()
    b.update_faces(np.arange(len(b.faces)) != 0)  # drop one triangle
    return write(tmp, "holed.stl", b)


def multi_body(tmp: Path) -> Path:
    return write(tmp, "two.stl", trimesh.util.concatenate([box(), box(at=(80.0, 0.0, 0.0))]))


def below_floor(tmp: Path) -> Path:
    return write(tmp, "below.stl", box(at=(0.0, 0.0, -120.0)))


def truncated_stl(tmp: Path) -> Path:
    p = write(tmp, "cut.stl", box())
    p.write_bytes(p.read_bytes()[:300])
    return p


def random_bytes(tmp: Path) -> Path:
    p = tmp / "noise.stl"
    p.write_bytes(np.random.default_rng(2).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    return p


def png_as_stl(tmp: Path) -> Path:
    from PIL import Image

    p = tmp / "picture.stl"
    Image.new("RGB", (8, 8)).save(p, format="PNG")
    return p


def seamed(tmp: Path) -> Path:
    p = tmp / "box.obj"
    seamed_obj(p, texture=False)
    return p


def textured(tmp: Path) -> Path:
    p = tmp / "box.obj"
    seamed_obj(p, texture=True)
    return p


CORPUS: list[tuple[str, Callable[[Path], Path], tuple[str, ...], int, tuple[str, ...]]] = [
    # name, maker, extra options, exit code, fragments of the output
    ("seamed cube", seamed, (), 0, ("merged", "seams")),
    ("textured seamed cube", textured, (), 0, ("merged",)),
    ("non-manifold pair", non_manifold, (), 3, ("non-manifold", "shared by more than two")),
    ("soup", soup, (), 3, ("triangle soup",)),
    ("NaN vertex", nan_vertex, (), 3, ("NaN", "vertex 3")),
    ("inverted", inverted, (), 0, ("flipped inside-out",)),
    ("holed", holed, (), 0, ("closed holes",)),
    ("huge", lambda t: write(t, "huge.stl", box(1e5)), (), 3, ("limit 40,000,000", "--pitch", "--units")),
    ("far from the origin", lambda t: write(t, "far.stl", box(10.0, at=(1e11, 0.0, 0.0))), (), 3,
     ("coordinates reach 1e+11 mm", "--units")),
    ("tiny", lambda t: write(t, "tiny.stl", box(0.05)), (), 3, ("0.05 × 0.05 × 0.05 mm", "--voxels", "--units")),
    ("tiny in metres", lambda t: write(t, "metres.stl", box(0.05)), ("--units", "m"), 0, ("×1000",)),
    ("below the floor", below_floor, (), 0, ("dropped to the floor",)),
    ("multi-body", multi_body, (), 0, ("250 parts",)),
    ("truncated STL", truncated_stl, (), 3, ("not a valid STL",)),
    ("random bytes", random_bytes, (), 3, ("not a valid STL",)),
    ("PNG named .stl", png_as_stl, (), 3, ("not a valid STL",)),
]


@pytest.mark.parametrize(("name", "make", "extra", "code", "fragments"), CORPUS, ids=[c[0] for c in CORPUS])
def test_corpus(tmp_path: Path, name: str, make: Callable[[Path], Path], extra: tuple[str, ...], code: int,
                fragments: tuple[str, ...]):
    src = make(tmp_path)
    # --units applies to both structures: pair a file in metres with itself
    dst = src if "--units" in extra else write(tmp_path, "dest.stl", box())
    r = run("plan", str(src), str(dst), "-q", "--strategy", "opt", *extra)
    assert r.exit_code == code, (name, r.output)
    assert "Traceback" not in r.output
    for frag in fragments:
        assert frag in r.output, (name, frag, r.output)
    if code:
        assert r.output.count("pnpcam: error:") == 1


# ------------------------------------------------------------------------- guards, figures


def test_pitch_absurd_and_max_cells_zero(tmp_path: Path):
    r = run("plan", "wall", "pyramid", "-q", "--pitch", "1e-300")
    assert r.exit_code == 3 and "inf cells" in r.output and "--pitch" in r.output
    r = run("plan", "wall", "pyramid", "-q", "--pitch", "-2")
    assert r.exit_code == 3 and "positive" in r.output
    r = run("plan", "wall", "pyramid", "-q", "--max-cells", "0")
    assert r.exit_code == 2 and "--max-cells" in r.output


def test_npy_guard_reads_header_only(tmp_path: Path):
    big = tmp_path / "big.npy"
    np.lib.format.open_memmap(big, mode="w+", dtype=np.bool_, shape=(400, 400, 400)).flush()
    r = run("plan", str(big), "pyramid", "-q")
    assert r.exit_code == 3 and "400 × 400 × 400 = 64,000,000 cells" in r.output and "--max-cells" in r.output


def test_vox_and_binvox_guards(tmp_path: Path):
    size = b"SIZE" + struct.pack("<ii", 12, 0) + struct.pack("<iii", 2048, 2048, 2048)
    vox = tmp_path / "big.vox"
    vox.write_bytes(b"VOX " + struct.pack("<i", 150) + b"MAIN" + struct.pack("<ii", 0, len(size)) + size)
    r = run("plan", str(vox), "pyramid", "-q")
    assert r.exit_code == 3 and "2048×2048×2048" in r.output and "limit" in r.output
    bv = tmp_path / "big.binvox"
    bv.write_bytes(b"#binvox 1\ndim 1000 1000 1000\ntranslate 0 0 0\nscale 1\ndata\n" + b"\x01\xff" * 8)
    r = run("plan", str(bv), "pyramid", "-q")
    assert r.exit_code == 3 and "1000 × 1000 × 1000" in r.output


def test_scene_and_alignment_guards():
    a = VoxelGrid(np.ones((60, 60, 10), bool), 10.0, "a")
    b = VoxelGrid(np.ones((60, 60, 12), bool), 10.0, "b")
    with pytest.raises(VoxelizeError, match="aligning grids of 60×60×10 and 60×60×12"):
        check_scene_size(a, b, SceneOptions(), 100_000)
    with pytest.raises(VoxelizeError, match="common grid"):
        check_scene_size(a, b, SceneOptions(align=False), 100_000)
    check_scene_size(a, b, SceneOptions(), 1_000_000)  # within the limit: no error


# ----------------------------------------------------------------------------------- scale


def test_scale_and_units_agree(tmp_path: Path):
    p = write(tmp_path, "c.stl", box(5.0))
    a = load_pair(str(p), str(p), LoadOptions(scale=10.0))
    b = load_pair(str(p), str(p), LoadOptions(scale=10.0, pitch_mm=10.0))
    assert a.source.count == b.source.count == 125
    r = run("plan", str(p), str(p), "-q", "--units", "cm", "-o", str(tmp_path / "p.json"))
    assert r.exit_code == 0, r.output
    doc = json.loads((tmp_path / "p.json").read_text())
    assert doc["inputs"][0]["parts"] == 125 and doc["inputs"][0]["size_mm"] == [50.0, 50.0, 50.0]
    r2 = run("plan", str(p), str(p), "-q", "--scale", "10")
    assert r2.exit_code == 0 and "125 parts" in r2.output


def test_voxels_one_pitch_for_the_pair(tmp_path: Path):
    r = run("plan", "starfish", "castle", "-q", "--voxels", "1500", "--strategy", "opt",
            "-o", str(tmp_path / "p.json"))
    assert r.exit_code == 0, r.output
    ins = json.loads((tmp_path / "p.json").read_text())["inputs"]
    assert ins[0]["pitch_mm"] == ins[1]["pitch_mm"]  # one scale: sizes kept
    assert abs(max(i["parts"] for i in ins) - 1500) <= 0.02 * 1500
    assert "one pitch" in r.output
    r = run("plan", "starfish", "castle", "-q", "--voxels", "1500", "--voxels-each", "--strategy", "opt",
            "-o", str(tmp_path / "q.json"))
    ins = json.loads((tmp_path / "q.json").read_text())["inputs"]
    assert ins[0]["pitch_mm"] != ins[1]["pitch_mm"]
    assert all(abs(i["parts"] - 1500) <= 0.02 * 1500 for i in ins)
    assert run("plan", "wall", "pyramid", "--voxels-each", "-q").exit_code == 3


def test_fit_machine_scales_and_builds(tmp_path: Path):
    big = write(tmp_path, "big.stl", box(3000.0))
    out = tmp_path / "job.gcode"
    r = run("build", str(big), str(big), "-q", "--fit", "grbl-gantry", "--strategy", "opt", "-o", str(out))
    assert r.exit_code == 0, r.output
    assert "--fit grbl-gantry" in r.output and "scaled by" in r.output and out.exists()
    r = run("build", str(big), str(big), "-q", "-o", str(tmp_path / "no.gcode"))
    assert r.exit_code == 3  # without --fit: the guard, naming the size


# ------------------------------------------------------------------------ outputs and plans


def test_output_errors_and_umask(tmp_path: Path):
    r = run("plan", "wall", "pyramid", "-q", "-o", str(tmp_path / "no" / "dir" / "p.json"))
    assert r.exit_code == 11 and "does not exist" in r.output
    assert not (tmp_path / "no").exists()
    old = os.umask(0o027)
    try:
        r = run("plan", "wall", "pyramid", "-q", "-o", str(tmp_path / "p.json"))
    finally:
        os.umask(old)
    assert r.exit_code == 0
    assert (tmp_path / "p.json").stat().st_mode & 0o777 == 0o640


def test_plan_file_hygiene(tmp_path: Path):
    out = tmp_path / "job.gcode"
    assert run("build", "wall", "pyramid", "-q", "-o", str(out)).exit_code == 0
    plan = tmp_path / "job.plan.json"
    doc = json.loads(plan.read_text())
    for bad, fragment in ((-1, "positive"), (20.0, "handles 10 mm parts")):
        d = dict(doc, pitch_mm=bad)
        plan.write_text(json.dumps(d))
        r = run("verify", str(out))
        assert r.exit_code == 5 and fragment in r.output, r.output
    d = dict(doc)
    d["source"] = [[1.5, 2, 0], *doc["source"][1:]]
    plan.write_text(json.dumps(d))
    r = run("verify", str(out))
    assert r.exit_code == 5 and "integers, got 1.5" in r.output


def test_fill_overhangs_warns_when_it_grows_the_job(tmp_path: Path):
    slab = trimesh.creation.box((100.0, 100.0, 10.0))
    slab.apply_translation((50.0, 50.0, 55.0))
    leg = trimesh.creation.box((10.0, 10.0, 50.0))
    leg.apply_translation((5.0, 5.0, 25.0))
    table = write(tmp_path, "table.stl", trimesh.util.concatenate([slab, leg]))
    r = run("plan", str(table), str(table), "-q", "--fill-overhangs", "--strategy", "opt")
    assert r.exit_code == 0, r.output
    assert "warning: --fill-overhangs added 495 parts" in r.output and "(105 -> 600 parts, 5.71×)" in r.output


def test_build_envelope_error_points_to_fit(tmp_path: Path):
    # (an -o in a missing folder is now refused before the work: exit 11, tests/test_outputs.py)
    r = run("build", "wall", "pyramid", "--pitch", "2", "-q", "-o", str(tmp_path / "j.gcode"))
    assert list(tmp_path.iterdir()) == []
    assert r.exit_code == 7 and "--fit grbl-gantry" in r.output and "scaled by 5" in r.output
