"""``[vacuum.sense]`` in a machine profile (issue 23): validated like every table, checked
against the dialect's ``[vacuum_sense.*]``, described in build's summary and the report."""

from __future__ import annotations

from pathlib import Path

import pytest
from jobs import tiny_job

from pnpcam.errors import ProfileError
from pnpcam.machine.profile import load_profile
from pnpcam.report.model import summary


def write(tmp_path: Path, base: str, body: str) -> Path:
    p = tmp_path / "m.toml"
    p.write_text(f'extends = "{base}"\n[machine]\nname = "m"\n{body}')
    return p


@pytest.mark.parametrize(("base", "body", "message"), [
    ("grbl-gantry", "[vacuum.sense]\nmethod = \"probe\"\nretry = 3\n", "unknown key 'vacuum.sense.retry'"),
    ("grbl-gantry", "[vacuum.sense]\ninput = \"z_probe\"\n", "not an input grbl can read"),
    ("grbl-gantry", "[vacuum.sense]\nheld_when = \"closed\"\n", "vacuum.sense.held_when"),
    ("grbl-gantry", "[vacuum.sense]\nretries = 11\n", "vacuum.sense.retries"),
    ("marlin-xyz", "[vacuum.sense]\nmethod = \"probe\"\ninput = \"z_probe\"\n", "vacuum.sense.method"),
    ("klipper-gantry", "[vacuum.sense]\n", "vacuum.sense.method"),  # two ways: say which
    ("linuxcnc-gantry-sensor", "[vacuum.sense]\ninput = 0\n", "use one of them"),
    ("linuxcnc-gantry", "[vacuum.sense]\ninput = \"x\"\n", "number of the digital input"),
])
def test_bad_sense_tables_are_refused_naming_the_key(tmp_path: Path, base: str, body: str, message: str) -> None:
    with pytest.raises(ProfileError, match=message):
        load_profile(str(write(tmp_path, base, body)))


def test_the_opposite_wiring_and_the_defaults(tmp_path: Path) -> None:
    p = load_profile(str(write(tmp_path, "grbl-gantry", "[vacuum.sense]\nheld_when = \"inactive\"\n")))
    assert p.sense is not None
    assert (p.sense.method, p.sense.input, p.sense.held_when, p.sense.retries) == ("probe", "probe", "inactive", 2)
    assert load_profile("grbl-gantry").sense is None


@pytest.mark.parametrize("machine", ["grbl-gantry-sensor", "marlin-xyz-sensor", "klipper-gantry-sensor",
                                     "linuxcnc-gantry-retry"])
def test_build_and_the_report_say_the_picks_are_sensed_and_what_a_retry_costs(machine: str) -> None:
    prof = load_profile(machine)
    text = prof.sense_text()
    assert "picks sensed" in text and f"up to {prof.sense.retries} times" in text  # type: ignore[union-attr]
    assert f"{prof.settle_on_s + prof.settle_off_s + 2 * prof.approach_mm * 60 / prof.approach_feed_mm_min:.1f} s each" in text
    assert "the estimate assumes no retry" in text
    job = tiny_job(machine)
    s = summary("t", job.plan, prof, job.timing, None)
    assert s.sense == text
    # the estimate is that of the job with no retry: the same as the profile without the switch
    plain = tiny_job(prof.extends or machine)
    assert job.timing.total_s == pytest.approx(plain.timing.total_s, rel=1e-9)
