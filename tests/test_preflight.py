"""Pre-flight against the controller's own settings (pnpcam.stream.preflight): parsers on
answers written from the firmware's report code, and every rule on good and bad settings."""

from __future__ import annotations

import dataclasses
import re
from functools import cache

import pytest
from hypothesis import given
from hypothesis import strategies as st
from jobs import profile, tiny_job

from pnpcam.errors import StreamError
from pnpcam.machine.profile import MachineProfile
from pnpcam.stream import preflight as pf

# ---------------------------------------------------------------------------- captured answers
# GRBL 1.1h, written from report.c (report_grbl_settings / report_ngc_parameters /
# report_gcode_modes): "\r\n" line ends, "ok" after each answer, messages in between.

GRBL_SETTINGS = (
    "[MSG:'$H'|'$X' to unlock]\r\n"
    "$0=10\r\n$1=255\r\n$2=0\r\n$3=0\r\n$4=0\r\n$5=0\r\n$6=0\r\n$10=1\r\n$11=0.010\r\n$12=0.002\r\n"
    "$13=0\r\n$20=1\r\n$21=0\r\n$22=1\r\n$23=0\r\n$24=25.000\r\n$25=500.000\r\n$26=250\r\n"
    "$27=1.000\r\n$30=1000\r\n$31=0\r\n$32=0\r\n"
    "$100=250.000\r\n$101=250.000\r\n$102=250.000\r\n"
    "$110=6000.000\r\n$111=6000.000\r\n$112=1800.000\r\n"
    "$120=500.000\r\n$121=500.000\r\n$122=200.000\r\n"
    "$130=800.000\r\n$131=800.000\r\n$132=300.000\r\n"
    "ok\r\n"
)
GRBL_OFFSETS = (
    "[G54:-400.000,-400.000,-250.000]\r\n[G55:0.000,0.000,0.000]\r\n[G56:0.000,0.000,0.000]\r\n"
    "[G57:0.000,0.000,0.000]\r\n[G58:0.000,0.000,0.000]\r\n[G59:-10.000,-20.000,-300.000]\r\n"
    "[G28:0.000,0.000,0.000]\r\n[G30:0.000,0.000,0.000]\r\n[G92:0.000,0.000,0.000]\r\n"
    "[TLO:0.000]\r\n[PRB:0.000,0.000,0.000:0]\r\nok\r\n"
)
GRBL_MODAL = "[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]\r\nok\r\n"


def grbl(settings: dict[int, float] | None = None, g54: tuple[float, float, float] = (-400.0, -400.0, -250.0),
         g92: tuple[float, float, float] = (0.0, 0.0, 0.0), tlo: float = 0.0, modal: str = GRBL_MODAL,
         drop: tuple[int, ...] = ()) -> pf.GrblSettings:
    """The captured answers with some settings and offsets changed (as text, then parsed)."""
    lines = []
    for ln in GRBL_SETTINGS.split("\r\n"):
        if ln.startswith("$") and "=" in ln:
            n = int(ln[1:].split("=")[0])
            if n in drop:
                continue
            if settings and n in settings:
                ln = f"${n}={settings[n]:.3f}"
        lines.append(ln)
    offs = GRBL_OFFSETS.replace("[G54:-400.000,-400.000,-250.000]", "[G54:{:.3f},{:.3f},{:.3f}]".format(*g54))
    offs = offs.replace("[G92:0.000,0.000,0.000]", "[G92:{:.3f},{:.3f},{:.3f}]".format(*g92))
    offs = offs.replace("[TLO:0.000]", f"[TLO:{tlo:.3f}]")
    return pf.grbl_settings("\r\n".join(lines), offs, modal)


@cache
def program(machine: str) -> str:
    return tiny_job(machine).program.text


@cache
def extent(machine: str) -> pf.ProgramExtent:
    return pf.program_extent(program(machine))


def settings_named(findings: tuple[pf.Finding, ...]) -> list[tuple[str, bool]]:
    return [(f.setting, f.fatal) for f in findings]


# ---------------------------------------------------------------------------- GRBL parsers


def test_grbl_settings_parse_real_answer() -> None:
    s = pf.parse_grbl_settings(GRBL_SETTINGS)
    assert s[130] == 800.0 and s[132] == 300.0 and s[112] == 1800.0 and s[11] == 0.01
    assert s[10] == 1 and len(s) == 34  # 22 global + 12 axis settings, noise and "ok" ignored


def test_grbl_settings_odd_spacing_and_startup_lines() -> None:
    s = pf.parse_grbl_settings("  $130 = 800.000  \n$N0=G54\n$N1=\n$131=+.5\nok\n[MSG:Caution: Unlocked]\n")
    assert s == {130: 800.0, 131: 0.5}


def test_grbl_settings_bad_value_names_the_line() -> None:
    with pytest.raises(StreamError, match=r"line 2: cannot read '\$131=abc'"):
        pf.parse_grbl_settings("$130=800.000\n$131=abc\nok\n")


def test_grbl_offsets_parse() -> None:
    o = pf.parse_grbl_offsets(GRBL_OFFSETS.replace("[PRB:0.000,0.000,0.000:0]", "[PRB:-1.500,2.000,-33.125:1]")
                              .replace("[TLO:0.000]", "[TLO:-2.250]"))
    assert o.coords["G54"] == (-400.0, -400.0, -250.0)
    assert o.coords["G59"] == (-10.0, -20.0, -300.0) and o.coords["G30"] == (0.0, 0.0, 0.0)
    assert o.tlo == -2.25 and o.probe == ((-1.5, 2.0, -33.125), True) and o.g92 == (0.0, 0.0, 0.0)


def test_grbl_offsets_four_axes_and_noise() -> None:
    o = pf.parse_grbl_offsets("[MSG:Pgm End]\n[G54:1.000,2.000,3.000,4.000]\n[G92:0.500,0.000,-1.000,0.000]\nok\n")
    assert o.coords["G54"] == (1.0, 2.0, 3.0) and o.g92 == (0.5, 0.0, -1.0) and o.probe is None


def test_grbl_offsets_errors() -> None:
    with pytest.raises(StreamError, match=r"no \[G54"):
        pf.parse_grbl_offsets("[G92:0.000,0.000,0.000]\nok\n")
    with pytest.raises(StreamError, match="line 1: G54 has 2 values"):
        pf.parse_grbl_offsets("[G54:0.000,0.000]\n")
    with pytest.raises(StreamError, match="line 2: cannot read the G92 values"):
        pf.parse_grbl_offsets("[G54:0,0,0]\n[G92:x,0,0]\n")


def test_grbl_modal_parse() -> None:
    m = pf.parse_grbl_modal(GRBL_MODAL)
    assert (m.motion, m.wcs, m.plane, m.units, m.distance, m.feed_mode) == ("G0", "G54", "G17", "G21", "G90", "G94")
    assert (m.spindle, m.coolant, m.program_flow, m.tool, m.feed, m.speed) == ("M5", ("M9",), None, 0, 0.0, 0.0)
    m = pf.parse_grbl_modal("ok\n[GC:G38.2 G56 G18 G20 G91 G93 M2 M3 M7 M8 T4 F600 S1000]\nok\n")
    assert (m.motion, m.wcs, m.plane, m.units, m.distance, m.feed_mode) == ("G38.2", "G56", "G18", "G20", "G91", "G93")
    assert (m.spindle, m.coolant, m.program_flow, m.tool, m.feed, m.speed) == ("M3", ("M7", "M8"), "M2", 4, 600.0, 1000.0)
    m = pf.parse_grbl_modal("[GC:G1 G54 G17 G21 G90 G94 M4 M9 T0 F250]")  # no variable spindle: no S
    assert m.speed is None and m.spindle == "M4"
    with pytest.raises(StreamError, match=r"no \[GC:"):
        pf.parse_grbl_modal("ok\n")


# Two readings of GRBL's answers nothing in pnpcam uses yet (the streamer reads the status
# report's own fields): kept here, with their tests, as the reading a resume or a status
# parser would start from.

def vacuum_on(modal: pf.GrblModal | str, profile: MachineProfile | None = None) -> bool:
    """Whether GRBL's ``$G`` state (parsed or raw text) has the vacuum output on.

    With ``profile``: only the output the profile's vacuum-on line switches counts (M8/M7 for a
    coolant relay, M3/M4 for the spindle output).  Without: any of M3, M4, M7, M8.
    """
    st = pf.parse_grbl_modal(modal) if isinstance(modal, str) else modal
    spindle_on = st.spindle in ("M3", "M4")
    coolant_on = any(c in ("M7", "M8") for c in st.coolant)
    if profile is None:
        return spindle_on or coolant_on
    words = profile.vacuum_lines(True)[-1].upper().split()
    if any(w in ("M3", "M4", "M03", "M04") for w in words):
        return spindle_on
    if "M7" in words or "M07" in words:
        return "M7" in st.coolant
    if "M8" in words or "M08" in words:
        return "M8" in st.coolant
    return spindle_on or coolant_on


def status_mpos(st: pf.GrblSettings) -> bool | None:
    """True when ``?`` reports ``MPos:`` ($10 bit 0 set), False for ``WPos:``, None if $10
    is unknown.  GRBL 1.1 also sends ``WCO:`` every few reports, so either can be converted
    (MPos = WPos + WCO)."""
    v = st.settings.get(10)
    return None if v is None else bool(int(v) & 1)


def status_buffer(st: pf.GrblSettings) -> bool | None:
    """True when ``?`` reports ``Bf:<planner blocks free>,<rx bytes free>`` ($10 bit 1)."""
    v = st.settings.get(10)
    return None if v is None else bool(int(v) & 2)


def test_vacuum_on_from_modal_state() -> None:
    coolant, spindle = profile("grbl-gantry"), profile("grbl-gantry-spindle")
    off = "[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]"
    m8 = "[GC:G1 G54 G17 G21 G90 G94 M5 M8 T0 F600 S0]"
    m3 = "[GC:G1 G54 G17 G21 G90 G94 M3 M9 T0 F600 S1000]"
    m4 = "[GC:G1 G54 G17 G21 G90 G94 M4 M9 T0 F600 S1000]"
    assert [vacuum_on(t) for t in (off, m8, m3, m4)] == [False, True, True, True]
    assert [vacuum_on(t, coolant) for t in (off, m8, m3, m4)] == [False, True, False, False]
    assert [vacuum_on(t, spindle) for t in (off, m8, m3, m4)] == [False, False, True, True]
    assert vacuum_on(pf.parse_grbl_modal(m8), coolant)


@pytest.mark.parametrize(("mask", "mpos", "buf"), [(0, False, False), (1, True, False), (2, False, True), (3, True, True)])
def test_status_report_mask(mask: int, mpos: bool, buf: bool) -> None:
    s = grbl({10: mask})
    assert (status_mpos(s), status_buffer(s)) == (mpos, buf)
    assert status_mpos(pf.GrblSettings({})) is None


# ---------------------------------------------------------------------------- GRBL rules


def test_grbl_gantry_with_its_documented_settings_passes() -> None:
    assert pf.check(grbl(), profile("grbl-gantry"), extent("grbl-gantry")) == ()
    assert pf.queries(profile("grbl-gantry")) == ("$$", "$#", "$G")


@pytest.mark.parametrize(("lock_ms", "delay_s", "warned"), [
    (255, 0.0, False),     # the profile's $1=255: steppers held, no delay at a stop
    (25, 0.0, True),       # GRBL's default: disabled at every stop, 25 ms a stop the estimate lacks
    (25, 0.025, False),    # a profile that models GRBL's default
    (255, 0.025, True),    # the estimate counts a delay GRBL does not wait
    (50, 0.025, True),
])
def test_stepper_idle_lock_against_the_stop_delay(lock_ms: int, delay_s: float, warned: bool) -> None:
    prof = profile("grbl-gantry")
    prof = dataclasses.replace(prof, timing=dataclasses.replace(prof.timing, stop_delay_s=delay_s))
    f = pf.check(grbl({1: lock_ms}), prof, extent("grbl-gantry"))
    assert [x.setting for x in f] == (["$1"] if warned else [])
    if warned:
        assert not f[0].fatal and f[0].value == str(lock_ms)
        assert f"stop_delay_s = {0.0 if lock_ms == 255 else lock_ms / 1000:g}" in f[0].message
        assert ("disables the steppers" in f[0].message) == (lock_ms != 255)


def test_junction_deviation_against_the_profile() -> None:
    f = pf.check(grbl({11: 0.02}), profile("grbl-gantry"), extent("grbl-gantry"))
    assert [(x.setting, x.value, x.needed, x.fatal) for x in f] == [("$11", "0.02", "0.01", False)]
    assert "send $11=0.01" in f[0].message and "junction_deviation_mm = 0.02" in f[0].message


def test_g54_z_window_from_the_formula() -> None:
    ext = extent("grbl-gantry")
    assert ext.wcs == "G54" and ext.axes_mm[2] == (10.0, 240.0)  # parts touch at Z10, clearance 240
    travel = pf.parse_grbl_settings(GRBL_SETTINGS)[132]
    lo, hi = pf.travel_window(travel, ext.axes_mm[2])
    assert (lo, hi) == (-310.0, -240.0)  # the window the issue measured on a real GRBL 1.1h


@pytest.mark.parametrize(("z", "ok"), [(-310.0, True), (-240.0, True), (-275.0, True),
                                        (-310.001, False), (-239.999, False), (0.0, False)])
def test_g54_z_window_ends_exactly(z: float, ok: bool) -> None:
    f = pf.check(grbl(g54=(-400.0, -400.0, z)), profile("grbl-gantry"), extent("grbl-gantry"))
    if ok:
        assert f == ()
        return
    assert settings_named(f) == [("G54 Z", True)]
    assert f[0].needed == "between -310 and -240" and "ALARM:2" in f[0].message
    assert ("Z10" if z < -310 else "Z240") in f[0].message  # the end that leaves the travel
    assert "$132" in f[0].message and "G54 Z" in str(f[0])


def test_g54_x_y_windows() -> None:
    ext = extent("grbl-gantry")
    (x0, x1), (y0, y1) = ext.axes_mm[0] or (0, 0), ext.axes_mm[1] or (0, 0)
    f = pf.check(grbl(g54=(-800.0 - x0 - 0.01, 0.0, -250.0)), profile("grbl-gantry"), ext)
    assert settings_named(f) == [("G54 X", True), ("G54 Y", True)]
    assert f[0].needed == f"between {-800 - x0:g} and {-x1:g}" and f[1].needed == f"between {-800 - y0:g} and {-y1:g}"


def test_g92_and_tool_length_offset_count() -> None:
    prof, ext = profile("grbl-gantry"), extent("grbl-gantry")
    f = pf.check(grbl(g92=(0.0, 0.0, -70.0)), prof, ext)  # -250 - 70 = -320 < -310
    assert settings_named(f) == [("G54 Z", True)]
    assert "G92 Z -70" in f[0].value and "= -320" in f[0].value and "G92.1" in f[0].message
    assert "between -240 and -170" in f[0].message  # the G54 window shifted by the G92 offset
    f = pf.check(grbl(tlo=15.0), prof, ext)  # -250 + 15 = -235 > -240
    assert settings_named(f) == [("G54 Z", True)] and "TLO 15" in f[0].value
    assert pf.check(grbl(g92=(0.0, 0.0, -50.0)), prof, ext) == ()  # -300 still fits


def test_soft_limits_off_still_refuses_but_says_the_frame() -> None:
    f = pf.check(grbl({20: 0}, g54=(-400.0, -400.0, -200.0)), profile("grbl-gantry"), extent("grbl-gantry"))
    assert settings_named(f) == [("G54 Z", True), ("$20", False)]
    assert "past the end of its travel" in f[0].message and "ALARM" not in f[0].message
    assert pf.check(grbl({20: 0}), profile("grbl-gantry"), extent("grbl-gantry")) == (f[1],)


def test_program_longer_than_the_travel() -> None:
    f = pf.check(grbl({132: 200.0}), profile("grbl-gantry"), extent("grbl-gantry"))
    assert settings_named(f) == [("$132", True)] and f[0].needed == "at least 230 mm"


def test_inch_reports_refused_and_offsets_converted() -> None:
    f = pf.check(grbl({13: 1}, g54=(-400 / 25.4, -400 / 25.4, -250 / 25.4)), profile("grbl-gantry"),
                 extent("grbl-gantry"))
    assert settings_named(f) == [("$13", True)] and "$13=0" in f[0].message


def test_homing_rules() -> None:
    prof = dataclasses.replace(profile("grbl-gantry"), home_at_start=True)
    assert pf.check(grbl(), prof, extent("grbl-gantry")) == ()
    f = pf.check(grbl({22: 0, 20: 0}), prof, extent("grbl-gantry"))
    assert settings_named(f) == [("$22", True), ("$22", False)]
    assert "error:5" in f[0].message and "cannot check the travel" in f[1].message
    f = pf.check(grbl({22: 0, 20: 0}), profile("grbl-gantry"), extent("grbl-gantry"))
    assert settings_named(f) == [("$22", False)]


def test_laser_mode_refused_only_for_a_spindle_vacuum() -> None:
    f = pf.check(grbl({32: 1}), profile("grbl-gantry-spindle"), extent("grbl-gantry-spindle"))
    assert settings_named(f) == [("$32", True)] and "$32=0" in f[0].message
    assert pf.check(grbl({32: 1}), profile("grbl-gantry"), extent("grbl-gantry")) == ()
    assert pf.check(grbl(), profile("grbl-gantry-spindle"), extent("grbl-gantry-spindle")) == ()


@pytest.mark.parametrize(("n", "value", "needed"), [
    (110, 5000.0, "at least 6000 mm/min (100 mm/s × 60)"),
    (111, 5999.0, "at least 6000 mm/min (100 mm/s × 60)"),
    (112, 1000.0, "at least 1800 mm/min (30 mm/s × 60)"),
    (120, 400.0, "at least 500 mm/s²"),
    (121, 499.5, "at least 500 mm/s²"),
    (122, 100.0, "at least 200 mm/s²"),
])
def test_rates_and_accelerations(n: int, value: float, needed: str) -> None:
    f = pf.check(grbl({n: value}), profile("grbl-gantry"), extent("grbl-gantry"))
    assert settings_named(f) == [(f"${n}", True)]
    assert f[0].needed == needed and f[0].value == f"{value:g}" and f"${n}" in f[0].message


def test_missing_settings_are_named() -> None:
    f = pf.check(grbl(drop=(131, 122)), profile("grbl-gantry"), extent("grbl-gantry"))
    assert settings_named(f) == [("$122", True), ("$131", True)]
    assert all(x.value == "not reported" for x in f)
    f = pf.check(dataclasses.replace(grbl(), offsets=None), profile("grbl-gantry"), extent("grbl-gantry"))
    assert settings_named(f) == [("G54 X", True), ("G54 Y", True), ("G54 Z", True)]


def test_active_wcs_from_modal_state_when_the_program_selects_none() -> None:
    text = "G21\nG90\nG0 Z240\nG0 X100 Y100\nG1 Z10 F600\n"
    ext = pf.program_extent(text)
    assert ext.wcs is None
    g59 = "[GC:G0 G59 G17 G21 G90 G94 M5 M9 T0 F0 S0]"  # $# G59 = (-10, -20, -300): X100 lands at +90
    f = pf.check(grbl(modal=g59), profile("grbl-gantry"), ext)
    assert settings_named(f) == [("G59 X", True), ("G59 Y", True)]  # Z fits: -290 … -60
    assert pf.check(grbl(), profile("grbl-gantry"), ext) == ()


def test_offset_set_by_the_program_wins_over_the_stored_one() -> None:
    text = "G10 L2 P1 X-400 Y-400 Z-250\nG54\nG0 Z240\nG0 X100 Y100\nG1 Z10 F600\n"
    ext = pf.program_extent(text)
    assert ext.wcs == "G54" and ext.wcs_set_mm == (-400.0, -400.0, -250.0)
    assert pf.check(grbl(g54=(0.0, 0.0, 0.0)), profile("grbl-gantry"), ext) == ()
    bad = pf.program_extent(text.replace("Z-250", "Z-200"))
    f = pf.check(grbl(), profile("grbl-gantry"), bad)
    assert settings_named(f) == [("G54 Z (set by the program)", True)]


@given(travel=st.floats(1.0, 2000.0), a=st.floats(-1000.0, 1000.0), b=st.floats(-1000.0, 1000.0),
       off=st.floats(-3000.0, 1000.0))
def test_travel_window_is_exactly_where_both_ends_fit(travel: float, a: float, b: float, off: float) -> None:
    lo_w, hi_w = min(a, b), max(a, b)
    lo, hi = pf.travel_window(travel, (lo_w, hi_w))
    fits = all(-travel <= w + off <= 0 for w in (lo_w, hi_w))
    margin = 1e-6 * (1 + abs(off) + travel)
    if lo + margin < off < hi - margin:
        assert fits
    if off < lo - margin or off > hi + margin:
        assert not fits


# ---------------------------------------------------------------------------- Marlin

MARLIN_M503 = (  # Marlin 2.1 M503 (settings.cpp report, forReplay false)
    "echo:; Linear Units:\n"
    "echo:  G21 ; (mm)\n"
    "echo:; Temperature Units:\n"
    "echo:  M149 C ; Units in Celsius\n"
    "echo:; Steps per unit:\n"
    "echo:  M92 X80.00 Y80.00 Z400.00 E93.00\n"
    "echo:; Max feedrates (units/s):\n"
    "echo:  M203 X150.00 Y150.00 Z20.00 E25.00\n"
    "echo:; Max Acceleration (units/s2):\n"
    "echo:  M201 X1000.00 Y1000.00 Z100.00 E5000.00\n"
    "echo:; Acceleration (units/s2) (P<print-accel> R<retract-accel> T<travel-accel>):\n"
    "echo:  M204 P1000.00 R1000.00 T1000.00\n"
    "echo:; Advanced (B<min_segment_time_us> S<min_feedrate> T<min_travel_feedrate> J<junc_dev>):\n"
    "echo:  M205 B20000.00 S0.00 T0.00 J0.01\n"
    "echo:; Home offset:\n"
    "echo:  M206 X0.00 Y0.00 Z0.00\n"
    "echo:; Material heatup parameters:\n"
    "echo:  M145 S0 H180.00 B60.00 F0\n"
    "ok\n"
)
MARLIN_M503_OLD = (  # Marlin 1.1 style: headings without "; ", per-extruder lines
    "echo:Steps per unit:\n"
    "echo:  M92 X80.00 Y80.00 Z4000.00 E500.00\n"
    "echo:Maximum feedrates (units/s):\n"
    "echo:  M203 X300.00 Y300.00 Z5.00 E25.00\n"
    "echo:  M203 T1 E40.00\n"
    "echo:Maximum Acceleration (units/s2):\n"
    "echo:  M201 X3000 Y3000 Z100 E10000\n"
    "echo:Accelerations: P=printing, R=retract and T=travel\n"
    "echo:  M204 P3000.00 R3000.00 T3000.00\n"
    "ok\n"
)
M211_NEW = ("echo:; Soft Endstops:\n"
            "echo:  M211 S1 ; ON\n"
            "echo:  Min:  X0.00 Y0.00 Z0.00   Max:  X700.00 Y700.00 Z300.00\n"
            "ok\n")
M211_OLD = "echo:Soft endstops: On   Min:  X0.00 Y0.00 Z0.00   Max:  X300.00 Y300.00 Z250.00\nok\n"


def test_marlin_m503_parse() -> None:
    m = pf.parse_marlin(MARLIN_M503, M211_NEW)
    assert m.units == "G21"
    assert m.commands["M203"] == {"X": 150.0, "Y": 150.0, "Z": 20.0, "E": 25.0}
    assert m.commands["M201"]["Z"] == 100.0 and m.commands["M92"]["Z"] == 400.0
    assert m.commands["M204"] == {"P": 1000.0, "R": 1000.0, "T": 1000.0}
    assert m.commands["M205"]["J"] == 0.01 and m.commands["M206"] == {"X": 0.0, "Y": 0.0, "Z": 0.0}
    assert "M149" in m.commands and "M145" in m.commands
    assert m.soft_endstops == pf.SoftEndstops(True, (0.0, 0.0, 0.0), (700.0, 700.0, 300.0))


def test_marlin_old_format_and_extruder_lines() -> None:
    m = pf.parse_marlin(MARLIN_M503_OLD)
    assert m.units is None and m.soft_endstops is None
    assert m.commands["M203"] == {"X": 300.0, "Y": 300.0, "Z": 5.0, "E": 25.0}  # the T1 line left out
    assert m.commands["M201"]["X"] == 3000.0


def test_m211_both_forms() -> None:
    assert pf.parse_m211(M211_OLD) == pf.SoftEndstops(True, (0.0, 0.0, 0.0), (300.0, 300.0, 250.0))
    off = pf.parse_m211("echo:Soft endstops: Off  Min:  X-5.00 Y-2.50 Z0.00  Max:  X305.00 Y300.00 Z250.00\n")
    assert off == pf.SoftEndstops(False, (-5.0, -2.5, 0.0), (305.0, 300.0, 250.0))
    assert pf.parse_m211(M211_NEW.replace("S1 ; ON", "S0 ; OFF")) == pf.SoftEndstops(
        False, (0.0, 0.0, 0.0), (700.0, 700.0, 300.0))
    assert pf.parse_m211("ok\n") is None


def test_marlin_good_settings_pass() -> None:
    assert pf.queries(profile("marlin-xyz")) == ("M503", "M211")
    assert pf.check(pf.parse_marlin(MARLIN_M503, M211_NEW), profile("marlin-xyz"), extent("marlin-xyz")) == ()


@pytest.mark.parametrize(("old", "new", "setting"), [
    ("M203 X150.00 Y150.00 Z20.00", "M203 X150.00 Y150.00 Z5.00", "M203 Z"),
    ("M203 X150.00 Y150.00 Z20.00", "M203 X100.00 Y150.00 Z20.00", "M203 X"),
    ("M201 X1000.00 Y1000.00 Z100.00", "M201 X1000.00 Y500.00 Z100.00", "M201 Y"),
    ("M201 X1000.00 Y1000.00 Z100.00", "M201 X1000.00 Y1000.00 Z50.00", "M201 Z"),
])
def test_marlin_rates_refused(old: str, new: str, setting: str) -> None:
    m = pf.parse_marlin(MARLIN_M503.replace(old, new), M211_NEW)
    f = pf.check(m, profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f)[0] == (setting, True) and setting in f[0].message
    if setting == "M203 X":  # and the rapid feed (F9000 = 150 mm/s) is still reachable on Y
        assert len(f) == 1


def test_marlin_rapid_feed_above_every_axis() -> None:
    m = pf.parse_marlin(MARLIN_M503.replace("M203 X150.00 Y150.00 Z20.00", "M203 X120.00 Y120.00 Z20.00"), M211_NEW)
    f = pf.check(m, profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f) == [("M203 X", True), ("M203 Y", True), ("M203", True)]
    assert "rapid_feed_mm_min" in f[2].message


def test_marlin_travel_acceleration_warns() -> None:
    m = pf.parse_marlin(MARLIN_M503.replace("T1000.00", "T500.00"), M211_NEW)
    f = pf.check(m, profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f) == [("M204 T", False)]


@pytest.mark.parametrize(("m211", "setting"), [
    ("Min:  X0.00 Y0.00 Z0.00   Max:  X700.00 Y700.00 Z200.00", "M211 Max Z"),
    ("Min:  X30.00 Y0.00 Z0.00   Max:  X700.00 Y700.00 Z300.00", "M211 Min X"),
    ("Min:  X0.00 Y0.00 Z12.00   Max:  X700.00 Y700.00 Z300.00", "M211 Min Z"),
    ("Min:  X0.00 Y0.00 Z0.00   Max:  X700.00 Y30.00 Z300.00", "M211 Max Y"),
])
def test_marlin_soft_endstops_vs_extent(m211: str, setting: str) -> None:
    text = M211_NEW.replace("Min:  X0.00 Y0.00 Z0.00   Max:  X700.00 Y700.00 Z300.00", m211)
    f = pf.check(pf.parse_marlin(MARLIN_M503, text), profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f) == [(setting, True)] and "clamps" in f[0].message


def test_marlin_soft_endstops_at_the_extent_exactly_fit() -> None:
    (x0, x1), (y0, y1), (z0, z1) = (r or (0.0, 0.0) for r in extent("marlin-xyz").axes_mm)
    text = f"echo:Soft endstops: On  Min:  X{x0:.2f} Y{y0:.2f} Z{z0:.2f}  Max:  X{x1:.2f} Y{y1:.2f} Z{z1:.2f}\n"
    assert pf.check(pf.parse_marlin(MARLIN_M503, text), profile("marlin-xyz"), extent("marlin-xyz")) == ()


def test_marlin_home_offset_is_already_in_m211() -> None:
    text = M211_OLD.replace("Z250.00", "Z200.00")
    m = pf.parse_marlin(MARLIN_M503.replace("M206 X0.00 Y0.00 Z0.00", "M206 X0.00 Y0.00 Z-50.00"), text)
    f = pf.check(m, profile("marlin-xyz"), extent("marlin-xyz"))
    assert ("M211 Max Z", True) in settings_named(f) and "M206 Z-50 is already included" in f[-1].message


def test_marlin_soft_endstops_off_or_unreported() -> None:
    off = M211_NEW.replace("S1 ; ON", "S0 ; OFF")
    f = pf.check(pf.parse_marlin(MARLIN_M503, off), profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f) == [("M211", False)]
    f = pf.check(pf.parse_marlin(MARLIN_M503, off.replace("Z300.00", "Z200.00")), profile("marlin-xyz"),
                 extent("marlin-xyz"))
    assert settings_named(f) == [("M211 Max Z", True), ("M211", False)] and "past the end" in f[0].message
    f = pf.check(pf.parse_marlin(MARLIN_M503), profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f) == [("M211", False)] and f[0].value == "not reported"


def test_marlin_inch_mode_refused() -> None:
    m = pf.parse_marlin(MARLIN_M503.replace("G21 ; (mm)", "G20 ; (in)"), M211_NEW)
    f = pf.check(m, profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f)[0] == ("G20", True) and "G21" in f[0].message


def test_marlin_missing_reports() -> None:
    f = pf.check(pf.parse_marlin("ok\n", M211_NEW), profile("marlin-xyz"), extent("marlin-xyz"))
    assert settings_named(f) == [("M203", True), ("M201", True)]


# ---------------------------------------------------------------------------- Klipper, LinuxCNC


@pytest.mark.parametrize(("machine", "where"), [("klipper-gantry", "printer.cfg"), ("linuxcnc-gantry", "INI file")])
def test_firmwares_that_cannot_report(machine: str, where: str) -> None:
    prof = profile(machine)
    assert pf.queries(prof) == ()
    res = pf.unreported(prof)
    f = pf.check(res, prof, extent(machine))
    assert len(f) == 1 and not f[0].fatal and where in f[0].message and "cannot check" in f[0].message


# ---------------------------------------------------------------------------- program extent


def test_extent_of_every_generated_program() -> None:
    for machine in ("grbl-gantry", "marlin-xyz", "klipper-gantry", "linuxcnc-gantry-sensor"):
        ext = extent(machine)
        prof = profile(machine)
        z = ext.axes_mm[2]
        assert z is not None and z[1] == prof.clearance_mm and z[0] >= prof.envelope_mm[2][0]
        assert ext.tip_mm(prof.tool_offset_mm)[2] == (z[0] + prof.tool_offset_mm[2], z[1] + prof.tool_offset_mm[2])
    assert extent("linuxcnc-gantry-sensor").wcs_set_mm == (-950.0, -750.0, -320.0)


def test_extent_skips_non_targets_and_scales_inches() -> None:
    text = "$H\nG28 Z\nG28 X Y\nG4 P0.5\nG92 X0 Y0\nSET_PIN PIN=vacuum VALUE=1\n(move 1/1 X999)\nG20\nG0 X1 Y2 Z3\n"
    ext = pf.program_extent(text)
    flat = [v for r in ext.axes_mm if r is not None for v in r]
    assert flat == pytest.approx([25.4, 25.4, 50.8, 50.8, 76.2, 76.2])
    assert ext.first_line[0] == (9, 9)


@pytest.mark.parametrize(("line", "match"), [
    ("G91", "line 2: G91"), ("G2 X1 Y1 I1 J0", "line 2: G2"), ("G53 G0 Z0", "line 2: G53"),
    ("G10 L20 P1 X0", "line 2: only G10 L2"), ("G55", "line 2: selects G55 after G54"), ("G0 X1 Q", "line 2: cannot read"),
])
def test_extent_refuses_what_it_cannot_bound(line: str, match: str) -> None:
    with pytest.raises(StreamError, match=match):
        pf.program_extent(f"G54\n{line}\nG0 X1\n")


def test_fatal_findings_come_first() -> None:
    f = pf.check(grbl({20: 0, 112: 1000.0}, g54=(-400.0, -400.0, -200.0)), profile("grbl-gantry"),
                 extent("grbl-gantry"))
    assert settings_named(f) == [("$112", True), ("G54 Z", True), ("$20", False)]


# ---------------------------------------------------------------------------- properties

_TARGET = re.compile(r"^G[01]\b")


@cache
def targets(machine: str) -> tuple[list[float], list[float], list[float]]:
    """Every X, Y, Z word of the program's G0/G1 lines, read independently of program_extent."""
    out: tuple[list[float], list[float], list[float]] = ([], [], [])
    for line in program(machine).splitlines():
        if _TARGET.match(line):
            for w in line.split()[1:]:
                if w[0] in "XYZ":
                    out["XYZ".index(w[0])].append(float(w[1:]))
    return out


offset = st.floats(-1200.0, 200.0).map(lambda v: round(v, 3))


@given(g54=st.tuples(offset, offset, offset), g92z=st.sampled_from([0.0, -20.0, 15.5]),
       tlo=st.sampled_from([0.0, -3.0, 7.25]))
def test_travel_findings_match_every_target_in_machine_space(g54: tuple[float, float, float], g92z: float,
                                                             tlo: float) -> None:
    """A "G54 a" finding exactly when some G0/G1 target lands outside [-$13a, 0] in machine space."""
    f = pf.check(grbl(g54=g54, g92=(0.0, 0.0, g92z), tlo=tlo), profile("grbl-gantry"), extent("grbl-gantry"))
    travel = (800.0, 800.0, 300.0)
    for i, a in enumerate("XYZ"):
        shift = g54[i] + (g92z + tlo if a == "Z" else 0.0)
        outside = any(not (-travel[i] - 1e-6 <= w + shift <= 1e-6) for w in targets("grbl-gantry")[i])
        assert (f"G54 {a}", True) in settings_named(f) if outside else f"G54 {a}" not in [x.setting for x in f]


@given(st.dictionaries(st.integers(0, 132), st.floats(-1e5, 1e5).map(lambda v: round(v, 3)), max_size=30))
def test_grbl_settings_round_trip(values: dict[int, float]) -> None:
    """Whatever report_util_float_setting prints ("$n=v.vvv\\r\\n"), parse_grbl_settings reads back."""
    text = "".join(f"${n}={v:.3f}\r\n" for n, v in values.items()) + "ok\r\n"
    assert pf.parse_grbl_settings(text) == values


def test_preflight_from_raw_answers() -> None:
    prof = profile("grbl-gantry")
    answers = {"$$": GRBL_SETTINGS, "$#": GRBL_OFFSETS.replace("-250.000]", "-200.000]"), "$G": GRBL_MODAL}
    assert set(answers) == set(pf.queries(prof))
    f = pf.preflight(prof, program("grbl-gantry"), answers)
    assert settings_named(f) == [("G54 Z", True)]
    assert pf.preflight(profile("marlin-xyz"), program("marlin-xyz"), {"M503": MARLIN_M503, "M211": M211_OLD}) == (
        pf.check(pf.parse_marlin(MARLIN_M503, M211_OLD), profile("marlin-xyz"), extent("marlin-xyz")))
    f = pf.preflight(profile("klipper-gantry"), program("klipper-gantry"), {})
    assert settings_named(f) == [("settings", False)]
