"""The wheel carries the profiles, dialects and samples, and an installed pnpcam finds them."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_contains_data_and_installed_layout_finds_it(tmp_path: Path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
        check=True, capture_output=True,
    )
    (whl,) = tmp_path.glob("pnpcam-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    for n in ("grbl-gantry", "marlin-xyz", "linuxcnc-gantry", "klipper-gantry"):
        assert f"pnpcam/_data/machines/{n}.toml" in names
    for d in ("grbl", "marlin", "linuxcnc", "klipper"):
        assert f"pnpcam/_data/postprocessors/{d}.toml" in names
    assert "pnpcam/_data/samples/wall.stl" in names
    assert "pnpcam/report/viewer.js" in names  # the report page inlines it
    site = tmp_path / "site"
    zipfile.ZipFile(whl).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-m", "pnpcam", "machines"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, check=True).stdout
    assert str(site / "pnpcam" / "_data" / "machines") in out and "klipper-gantry" in out
    out = subprocess.run([sys.executable, "-m", "pnpcam", "plan", "cube", "wall", "-q"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, check=True).stdout
    assert "lower bound" in out
