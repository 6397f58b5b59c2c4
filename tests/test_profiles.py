from __future__ import annotations

import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from pnpcam.cli import main
from pnpcam.errors import DialectError, ProfileError
from pnpcam.machine.profile import list_profiles, load_profile
from pnpcam.post.dialect import dialect_from_dict
from pnpcam.resources import data_dir

BASE = (data_dir("machines") / "grbl-gantry.toml").read_text()


def test_bundled_profiles_load():
    names = [n for n, _ in list_profiles()]
    for n in ("grbl-gantry", "marlin-xyz", "linuxcnc-gantry", "klipper-gantry"):
        assert n in names
        p = load_profile(n)
        assert (p.part_mm > 0 and p.dialect.name in p.source) or p.dialect.name


def test_extends_overrides_only_what_it_says():
    p = load_profile("grbl-gantry-spindle")
    base = load_profile("grbl-gantry-paper")
    assert p.vacuum_lines(True) == ["M3 S1000"] and p.vacuum_lines(False) == ["M5"]
    assert p.limits == base.limits and p.extends == "grbl-gantry-paper" and p.travel == base.travel


def write(tmp: Path, name: str, text: str) -> Path:
    f = tmp / f"{name}.toml"
    f.write_text(text)
    return f


def test_unknown_key_rejected_with_file_and_key(tmp_path: Path):
    write(tmp_path, "m", BASE.replace("[motion]", "[motion]\nclearence_mm = 5"))
    with pytest.raises(ProfileError, match=r"m.toml: unknown key 'motion.clearence_mm'"):
        load_profile("m", (tmp_path,))


@pytest.mark.parametrize("old,new,match", [
    ("max_velocity_mm_s = [100.0, 100.0, 30.0]", "max_velocity_mm_s = [0.0, 100.0, 30.0]", "limits.max_velocity_mm_s"),
    ("max_accel_mm_s2 = [500.0, 500.0, 200.0]", "max_accel_mm_s2 = [5e9, 500.0, 200.0]", "absurd"),
    ('dialect = "grbl"', 'dialect = "fanuc"', "unknown dialect 'fanuc'"),
    ('method = "coolant"', 'method = "mist"', "vacuum.method"),
    ("clearance_mm = 240.0", "clearance_mm = 400.0", "outside the Z envelope"),
    ('mode = "user"', 'mode = "sometimes"', "work_offset.mode"),
    ("part_mm = 10.0", 'part_mm = "ten"', "grid.part_mm"),
])
def test_bad_values(tmp_path: Path, old, new, match):
    assert old in BASE
    write(tmp_path, "m", BASE.replace(old, new))
    with pytest.raises(ProfileError, match=match):
        load_profile("m", (tmp_path,))


def test_extends_loop_and_unknown_machine(tmp_path: Path):
    write(tmp_path, "a", 'extends = "b"\n[machine]\nname="a"\n')
    write(tmp_path, "b", 'extends = "a"\n[machine]\nname="b"\n')
    with pytest.raises(ProfileError, match="loops"):
        load_profile("a", (tmp_path,))
    with pytest.raises(ProfileError, match="unknown machine 'nope'"):
        load_profile("nope")


def test_user_dir_via_env_shadows(tmp_path: Path, monkeypatch):
    write(tmp_path, "grbl-gantry", BASE.replace('description = "', 'description = "MINE '))
    monkeypatch.setenv("PNPCAM_MACHINES_DIR", str(tmp_path))
    assert load_profile("grbl-gantry").description.startswith("MINE")
    r = CliRunner().invoke(main, ["machines"])
    assert r.exit_code == 0 and str(tmp_path) in r.output and "marlin-xyz" in r.output


def test_machines_show():
    r = CliRunner().invoke(main, ["machines", "show", "grbl-gantry-spindle"])
    assert r.exit_code == 0 and "extends grbl-gantry" in r.output and "M3 S1000" in r.output
    assert CliRunner().invoke(main, ["machines", "show", "nope"]).exit_code == 6


def test_dialect_must_list_what_it_emits():
    doc = {"dialect": {"name": "x", "firmware": "X", "accepted": ["G0", "G1", "G4"]},
           "dwell": {"units": "s"},
           "vacuum": {"v": {"on": ["M8"], "off": ["M9"], "source": "s"}}}
    with pytest.raises(DialectError, match=r"emits M8"):
        dialect_from_dict(doc, "x.toml")
    doc["dialect"]["accepted"] += ["M8", "M9"]
    doc["dialect"]["colour"] = "red"
    with pytest.raises(DialectError, match=r"unknown key 'dialect\.colour'"):
        dialect_from_dict(doc, "x.toml")
    del doc["dialect"]["colour"]
    doc["vacuum"]["v"]["on"] = ["M8 {pin}"]
    with pytest.raises(DialectError, match="not a plain G-code word"):
        dialect_from_dict(doc, "x.toml")


def test_adaptive_margin_must_cover_the_approach(tmp_path: Path):
    write(tmp_path, "m", re.sub(r"clearance_margin_mm = [\d.]+", "clearance_margin_mm = 1.0", BASE))
    with pytest.raises(ProfileError, match="clearance_margin_mm"):
        load_profile("m", (tmp_path,))


def test_dialect_messages_are_validated():
    import tomllib

    base = tomllib.loads((data_dir("postprocessors") / "grbl.toml").read_text())
    d = dialect_from_dict(base, "grbl.toml")
    meaning = dict(d.messages)
    assert meaning["error:9"].startswith("G-code is locked") and "error:99" not in meaning
    with pytest.raises(DialectError, match=r"'messages\.oops 9'"):
        dialect_from_dict({**base, "messages": {"source": "x", "oops 9": "text"}}, "grbl.toml")
    with pytest.raises(DialectError, match=r"messages\.source"):
        dialect_from_dict({**base, "messages": {"error:9": "text"}}, "grbl.toml")


def test_home_at_start_needs_a_dialect_that_can_home(tmp_path: Path):
    write(tmp_path, "lc", 'extends = "linuxcnc-gantry"\n[machine]\nname = "lc"\n[motion]\nhome_at_start = true\n')
    with pytest.raises(ProfileError, match=r"motion.home_at_start.*has no 'program.home' lines"):
        load_profile("lc", (tmp_path,))
    write(tmp_path, "g", 'extends = "grbl-gantry"\n[machine]\nname = "g"\n[motion]\nhome_at_start = true\n')
    prof = load_profile("g", (tmp_path,))
    assert prof.home_at_start
    from jobs import tiny_job

    from pnpcam.job import build_job
    from pnpcam.verify.simulate import verify_program

    job = build_job(tiny_job("grbl-gantry").plan, prof)
    lines = job.program.text.splitlines()
    assert lines.index("$H") < next(i for i, x in enumerate(lines) if "move 1/" in x)
    # GRBL answers every G-code line with error:9 in its power-up alarm until $H: homing first
    # (its outputs, the vacuum included, are off at power-up), then the vacuum off
    assert next(x for x in lines if not x.startswith("(")) == "$H" and lines.index("$H") < lines.index("M9")
    assert verify_program(job.program.text, prof, job.plan).ok


def test_vacuum_confirm_needs_a_capable_dialect_and_its_parameters(tmp_path: Path):
    write(tmp_path, "g", 'extends = "grbl-gantry"\n[machine]\nname = "g"\n[vacuum]\nconfirm = true\n')
    with pytest.raises(ProfileError, match=r"'vacuum.confirm'.*cannot wait for a vacuum sensor"):
        load_profile("g", (tmp_path,))
    write(tmp_path, "l", 'extends = "linuxcnc-gantry"\n[machine]\nname = "l"\n[vacuum]\nconfirm = true\n')
    with pytest.raises(ProfileError, match=r"'vacuum.params.input'.*vacuum sensor"):
        load_profile("l", (tmp_path,))


def test_marlin_waits_for_the_vacuum_switch(tmp_path: Path):
    from jobs import tiny_job

    from pnpcam.job import build_job
    from pnpcam.verify.simulate import verify_program

    write(tmp_path, "mz", 'extends = "marlin-xyz"\n[machine]\nname = "mz"\n[vacuum]\nconfirm = true\n'
                          'params = { fan = 0, sensor_pin = 3 }\n')
    prof = load_profile("mz", (tmp_path,))
    job = build_job(tiny_job("marlin-xyz").plan, prof)
    lines = job.program.text.splitlines()
    on = [i for i, x in enumerate(lines) if x == "M106 P0 S255"]
    assert on and all(lines[i + 1] == "M226 P3 S1" for i in on)
    assert verify_program(job.program.text, prof, job.plan).ok


def test_vacuum_confirm_on_fail_allows_only_the_move_number():
    import tomllib

    base = tomllib.loads((data_dir("postprocessors") / "linuxcnc.toml").read_text())
    bad = {**base, "vacuum_confirm": {**base["vacuum_confirm"], "on_fail": ["o$input if [1]"]}}
    with pytest.raises(DialectError, match=r"only substitution here is \$move"):
        dialect_from_dict(bad, "linuxcnc.toml")


def test_timing_quirks_are_validated(tmp_path: Path):
    """``[timing]``: the new choices are checked, and G0 at the rapid feed needs a dialect that
    writes F on G0 (GRBL's does not: its G0 runs at the axes' limits)."""
    write(tmp_path, "m", BASE.replace("[timing]", "[timing]\nrapids_at_feed = true"))
    with pytest.raises(ProfileError, match=r"m.toml: .*timing.rapids_at_feed.*writes G0 without F"):
        load_profile("m", (tmp_path,))
    write(tmp_path, "m", BASE.replace("[timing]", '[timing]\njunction_acceleration = "block-ish"'))
    with pytest.raises(ProfileError, match=r"timing\.junction_acceleration"):
        load_profile("m", (tmp_path,))
    write(tmp_path, "m", BASE.replace("[timing]", '[timing]\nstop_segments = "scurve"'))
    with pytest.raises(ProfileError, match=r"timing\.stop_segments"):
        load_profile("m", (tmp_path,))
    marlin, lcnc = load_profile("marlin-xyz").timing, load_profile("linuxcnc-gantry").timing
    assert marlin.rapid_path_mm_min == load_profile("marlin-xyz").rapid_feed_mm_min and marlin.junction_acceleration == "block"
    assert lcnc.stop_segments == "trapezoid" and lcnc.max_path_velocity_mm_s == 120.0 and lcnc.rapid_path_mm_min == 0.0
