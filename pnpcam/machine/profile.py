"""Machine profiles: the gantry as validated data (reference: ``docs/machines.md``).

A profile names its firmware dialect, work envelope, where grid cell ``(0, 0, 0)`` sits, the
stock layout, clearance, tool offset, vacuum method and settle dwells, per-axis limits and
serial defaults.  ``extends = "other"`` takes another profile and overrides tables key by key.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pnpcam.errors import ProfileError
from pnpcam.plan.stock import SIDES, StockSpec
from pnpcam.post.dialect import Dialect, load_dialect_file
from pnpcam.resources import data_dir
from pnpcam.tomlschema import Table, deep_merge

ENV_MACHINES = "PNPCAM_MACHINES_DIR"
ENV_DIALECTS = "PNPCAM_DIALECTS_DIR"
_PARAM = re.compile(r"^[A-Za-z0-9_.\-]+$")

#: every key of each profile table ("" = the top level; ``vacuum.params`` depends on the
#: dialect): lets a misspelt required key be named (:class:`pnpcam.tomlschema.Table`)
PROFILE_KEYS: dict[str, tuple[str, ...]] = {
    "": ("extends", "machine", "envelope", "grid", "stock", "motion", "limits", "tool", "vacuum",
         "work_offset", "serial", "timing"),
    "machine": ("name", "description", "dialect"),
    "envelope": ("x_mm", "y_mm", "z_mm"),
    "grid": ("part_mm", "origin_mm"),
    "stock": ("side", "gap_cells", "offset_cells", "row_cells", "layers"),
    "motion": ("clearance_mm", "approach_mm", "approach_feed_mm_min", "rapid_feed_mm_min", "travel",
               "clearance_mode", "clearance_margin_mm", "side_margin_mm", "lift", "home_at_start",
               "corner_blend_mm", "blend_raise_mm"),
    "limits": ("max_velocity_mm_s", "max_accel_mm_s2", "max_jerk_mm_s3"),
    "tool": ("offset_mm", "footprint_mm", "pick_tolerance_mm"),
    "vacuum": ("method", "params", "confirm", "settle_on_s", "settle_off_s", "sense"),
    "vacuum.sense": ("method", "input", "held_when", "retries", "poll_s", "timeout_s"),
    "work_offset": ("mode", "machine_mm"),
    "serial": ("baud", "flow_control", "rx_buffer_bytes", "max_in_flight", "protocol", "checksums"),
    "timing": ("planner", "junction_deviation_mm", "square_corner_velocity_mm_s", "source", "stop_segments",
               "max_path_velocity_mm_s", "rapids_at_feed", "junction_acceleration", "stop_delay_s"),
}


@dataclass(frozen=True)
class Limits:
    """Per-axis kinematic limits, each ``(x, y, z)``."""

    max_velocity_mm_s: tuple[float, float, float]
    max_accel_mm_s2: tuple[float, float, float]
    max_jerk_mm_s3: tuple[float, float, float]


@dataclass(frozen=True)
class TimingModel:
    """How the firmware's planner joins segments (``[timing]``, see :mod:`pnpcam.timing.planner`).

    Attributes:
        planner: ``"stop"`` (rest at every vertex, ruckig jerk-limited), ``"junction_deviation"``
            (GRBL ``$11``, Marlin ``JUNCTION_DEVIATION_MM``) or ``"square_corner"`` (Klipper).
        junction_deviation_mm: δ of the junction-deviation model.
        square_corner_velocity_mm_s: Klipper's ``square_corner_velocity``.
        source: where the setting comes from (firmware default or the machine's configuration).
        stop_segments: the ``stop`` model's rest-to-rest profile: ``"jerk_limited"`` (ruckig,
            with the profile's jerk limits) or ``"trapezoid"`` (constant acceleration: a planner
            without jerk control, such as LinuxCNC 2.9's).
        max_path_velocity_mm_s: the firmware's cap on the path speed of every move, rapids
            included (LinuxCNC ``[TRAJ] MAX_LINEAR_VELOCITY``); 0: none.
        rapid_path_mm_min: the path speed limit of a rapid (G0), mm/min: the profile's
            ``motion.rapid_feed_mm_min`` where the firmware runs G0 at the program's F
            (``[timing] rapids_at_feed``, Marlin), else 0 (as fast as the axes allow, GRBL).
        junction_acceleration: the junction-deviation model's corner acceleration: ``"axes"``
            (the largest the axes allow along the corner, GRBL) or ``"block"`` (also at most the
            next block's own acceleration, Marlin).
        stop_delay_s: time the firmware spends each time motion comes to rest (the end of every
            chain) before it carries on: GRBL 1.1's stepper idle lock (``stepper.c``
            ``st_go_idle()`` waits ``$1`` ms inside the step interrupt when the step segments
            run out, before the cycle stop); 0: none.
    """

    planner: str
    junction_deviation_mm: float
    square_corner_velocity_mm_s: float
    source: str
    stop_segments: str = "jerk_limited"
    max_path_velocity_mm_s: float = 0.0
    rapid_path_mm_min: float = 0.0
    junction_acceleration: str = "axes"
    stop_delay_s: float = 0.0


@dataclass(frozen=True)
class Serial:
    """Serial-port defaults for the streamer."""

    baud: int
    flow_control: str  # "none", "rtscts" or "xonxoff"
    rx_buffer_bytes: int  # controller receive buffer (char-count protocol)
    max_in_flight: int  # lines sent before their "ok" (ok-per-line protocol)
    protocol: str  # "char-count" (GRBL) or "ok-per-line" (Marlin, Klipper)
    checksums: bool  # ok-per-line: send N<n> … *<xor> and honour "Resend: N" (Marlin)


@dataclass(frozen=True)
class Sense:
    """A vacuum switch that tells whether a part is held (``[vacuum.sense]``).

    Attributes:
        method: the dialect's way to read it (``[vacuum_sense.NAME]``, see
            :class:`pnpcam.post.dialect.VacuumSense`).
        input: which input (GRBL ``probe``; Marlin an M119 label such as ``z_probe``; Klipper a
            ``[gcode_button]`` name or an endstop; LinuxCNC a ``motion.digital-in`` number).
        held_when: ``"active"`` (the input reads active while a part is held: a switch that
            closes at vacuum, GRBL ``P`` in ``Pn:``) or ``"inactive"`` (the opposite wiring).
        retries: how many times a failed pick is tried again before the job stops.
        poll_s: streamed machines with status reports (GRBL): the status query period while a
            part is carried, s.
        timeout_s: LinuxCNC: how long the program waits for the switch after "vacuum on", s.
    """

    method: str
    input: str
    held_when: str
    retries: int
    poll_s: float
    timeout_s: float


@dataclass(frozen=True)
class MachineProfile:
    """A resolved, validated machine profile (all lengths mm, times s)."""

    name: str
    description: str
    dialect: Dialect
    envelope_mm: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    part_mm: float
    grid_origin_mm: tuple[float, float, float]
    stock: StockSpec
    clearance_mm: float
    approach_mm: float
    approach_feed_mm_min: float
    rapid_feed_mm_min: float
    travel: str  # "x_then_y" or "xy"
    clearance_mode: str  # "fixed" (every travel at clearance_mm), "adaptive" or "overlap"
    clearance_margin_mm: float  # adaptive/overlap: gap kept above every part the travel passes over
    side_margin_mm: float  # overlap: horizontal gap kept beside parts while climbing or descending
    lift: str  # overlap: "approach_feed" or "rapid" for the vertical lift off a pick or a place
    corner_blend_mm: float  # overlap: largest arc a travel's corners are blended with; 0: sharp corners
    blend_raise_mm: float  # overlap: how much higher than its taut path a blended travel may run
    home_at_start: bool  # emit the dialect's homing lines before the first move
    tool_offset_mm: tuple[float, float, float]
    tool_footprint_mm: float  # width of the gripper (cup and body) below the clearance plane
    pick_tolerance_mm: float
    vacuum_method: str
    vacuum_params: dict[str, str]
    vacuum_confirm: bool  # wait for the vacuum sensor after every vacuum on (dialect vacuum_confirm)
    settle_on_s: float
    settle_off_s: float
    limits: Limits
    timing: TimingModel
    work_offset: str  # "set" or "user"
    work_offset_mm: tuple[float, float, float]
    serial: Serial
    source: str
    extends: str | None
    sense: Sense | None = None  # a vacuum switch reports the grip ([vacuum.sense]); None: no sensing

    def retry_s(self) -> float:
        """Machine time of one retry of a failed pick (s): the two vacuum settle dwells and
        ``approach_mm`` up and down at the approach feed."""
        return self.settle_off_s + self.settle_on_s + 2 * self.approach_mm / (self.approach_feed_mm_min / 60.0)

    def sense_text(self) -> str:
        """What the profile's vacuum switch does, in words ("" without ``[vacuum.sense]``): who
        reads it, how many retries and what one costs (the estimate assumes none)."""
        s = self.sense
        if s is None:
            return ""
        way = (self.dialect.sense or {})[s.method]
        by = ("the program itself (M66 and an O-word retry loop)" if way.how == "program"
              else f"the streamer ({'the status report' if way.how == 'status' else ' + '.join(way.query)})")
        return (f"picks sensed: a vacuum switch on {s.input} ({s.method}, held when {s.held_when}) read by {by}; "
                f"a failed pick is retried up to {s.retries} times, {self.retry_s():.1f} s each "
                "(the estimate assumes no retry)")

    def confirm_lines(self, move: int | None = None) -> list[str]:
        """The lines that wait for the vacuum sensor after "vacuum on" at 1-based ``move``
        (``$move`` left in place when None); empty when the profile does not confirm."""
        c = self.dialect.confirm
        if not self.vacuum_confirm or c is None:
            return []
        tail = [line if move is None else line.replace("$move", str(move)) for line in c.on_fail]
        return [" ".join(_subst(w, self.vacuum_params) for w in words) for words in c.wait] + tail

    def vacuum_lines(self, on: bool) -> list[str]:
        """The dialect's vacuum on/off lines with this profile's parameters filled in."""
        m = self.dialect.vacuum[self.vacuum_method]
        out = [" ".join(w) for w in m.sync_before]
        for words in m.on if on else m.off:
            out.append(" ".join(_subst(w, self.vacuum_params) for w in words))
        return out


def _subst(word: str, params: dict[str, str]) -> str:
    if "$" not in word:
        return word
    head, name = word.split("$", 1)
    return head + params[name]


def profile_from_dict(doc: dict[str, Any], where: str, dialect: Dialect, extends: str | None) -> MachineProfile:
    """Validate a merged profile document (``extends`` already applied)."""
    keys_of = PROFILE_KEYS
    top = Table(doc, where, ProfileError, keys=keys_of[""])
    top.used.add("extends")
    m = top.sub("machine", required=True, keys=keys_of["machine"])
    env = top.sub("envelope", required=True, keys=keys_of["envelope"])
    grid = top.sub("grid", required=True, keys=keys_of["grid"])
    st = top.sub("stock", keys=keys_of["stock"])
    mo = top.sub("motion", required=True, keys=keys_of["motion"])
    lim = top.sub("limits", required=True, keys=keys_of["limits"])
    tool = top.sub("tool", keys=keys_of["tool"])
    vac = top.sub("vacuum", required=True, keys=keys_of["vacuum"])
    wo = top.sub("work_offset", keys=keys_of["work_offset"])
    ser = top.sub("serial", keys=keys_of["serial"])
    tim = top.sub("timing", keys=keys_of["timing"])
    m.str_("dialect")
    x = env.vec("x_mm", 2, hi=10_000, lo=-10_000)
    y = env.vec("y_mm", 2, hi=10_000, lo=-10_000)
    z = env.vec("z_mm", 2, hi=10_000, lo=-10_000)
    for k, (a, b) in (("x_mm", x), ("y_mm", y), ("z_mm", z)):
        if b <= a:
            raise env.fail(k, f"upper limit {b:g} must exceed lower limit {a:g}")
    method = vac.str_("method", choices=tuple(dialect.vacuum))
    raw_params = vac.sub("params")
    params: dict[str, str] = {}
    confirm = vac.bool_("confirm", False)
    if confirm and dialect.confirm is None:
        raise vac.fail("confirm", f"dialect {dialect.name} ({dialect.path}) cannot wait for a vacuum sensor "
                                  "(no [vacuum_confirm]); set it to false")
    needed = list(dialect.vacuum[method].params)
    needed += [n for n in (dialect.confirm.params if confirm and dialect.confirm else ()) if n not in needed]
    for pname in needed:
        if not raw_params.has(pname):
            what = "waiting for the vacuum sensor" if pname not in dialect.vacuum[method].params else f"vacuum method {method!r}"
            raise raw_params.fail(pname, f"{what} of dialect {dialect.name} needs this parameter")
        v = raw_params.data[pname]
        raw_params.used.add(pname)
        if isinstance(v, bool) or not isinstance(v, int | float | str) or not _PARAM.match(str(v)):
            raise raw_params.fail(pname, f"must be a number or a plain identifier, got {v!r}")
        params[pname] = str(v)
    raw_params.done()
    sense = _sense(vac, dialect, confirm)
    wo_mode = wo.str_("mode", "user", choices=("set", "user", "none"))
    if wo_mode == "set" and not dialect.work_offset_set:
        raise wo.fail("mode", f"dialect {dialect.name} cannot set a work offset; use 'user' or 'none'")
    if wo_mode == "user" and not dialect.work_offset_select:
        raise wo.fail("mode", f"dialect {dialect.name} has no work coordinate systems; use 'none'")
    part_mm = grid.float_("part_mm", lo=0.5, hi=500, lo_open=True)
    rapid_feed = mo.float_("rapid_feed_mm_min", lo=1.0, hi=200_000)
    if tim.bool_("rapids_at_feed", False) and not dialect.rapid_needs_feed:
        raise tim.fail("rapids_at_feed", f"dialect {dialect.name} ({dialect.path}) writes G0 without F, so the "
                                         "firmware cannot run it at the profile's rapid feed; set it to false")
    prof = MachineProfile(
        name=m.str_("name"),
        description=m.str_("description", ""),
        dialect=dialect,
        envelope_mm=((x[0], x[1]), (y[0], y[1]), (z[0], z[1])),
        part_mm=part_mm,
        grid_origin_mm=_vec3(grid.vec("origin_mm", 3, lo=-10_000, hi=10_000)),
        stock=StockSpec(
            side=st.str_("side", "+y", choices=SIDES),
            gap_cells=st.int_("gap_cells", 1, lo=0, hi=1000),
            offset_cells=st.int_("offset_cells", 0, lo=-1000, hi=1000),
            row_cells=st.int_("row_cells", 0, lo=0, hi=10_000) or None,
            layers=st.int_("layers", 1, lo=1, hi=1000),
        ),
        clearance_mm=mo.float_("clearance_mm", lo=-10_000, hi=10_000),
        approach_mm=mo.float_("approach_mm", 5.0, lo=0.0, hi=100, lo_open=True),
        approach_feed_mm_min=mo.float_("approach_feed_mm_min", lo=1.0, hi=100_000),
        rapid_feed_mm_min=rapid_feed,
        travel=mo.str_("travel", "x_then_y", choices=("x_then_y", "xy")),
        clearance_mode=mo.str_("clearance_mode", "fixed", choices=("fixed", "adaptive", "overlap")),
        clearance_margin_mm=mo.float_("clearance_margin_mm", 10.0, lo=0.0, hi=1000),
        side_margin_mm=mo.float_("side_margin_mm", 1.0, lo=0.0, hi=1000),
        lift=mo.str_("lift", "approach_feed", choices=("approach_feed", "rapid", "path")),
        home_at_start=mo.bool_("home_at_start", False),
        corner_blend_mm=mo.float_("corner_blend_mm", 0.0, lo=0.0, hi=1000),
        blend_raise_mm=mo.float_("blend_raise_mm", 0.5, lo=0.0, hi=100),
        tool_offset_mm=_vec3(tool.vec("offset_mm", 3, [0.0, 0.0, 0.0], lo=-1000, hi=1000)),
        tool_footprint_mm=tool.float_("footprint_mm", part_mm, lo=0.0, hi=500),
        pick_tolerance_mm=tool.float_("pick_tolerance_mm", 0.5, lo=0.0, hi=50, lo_open=True),
        vacuum_method=method,
        vacuum_params=params,
        vacuum_confirm=confirm,
        settle_on_s=vac.float_("settle_on_s", lo=0.0, hi=60),
        settle_off_s=vac.float_("settle_off_s", lo=0.0, hi=60),
        limits=Limits(
            _vec3(lim.vec("max_velocity_mm_s", 3, lo=0.0, hi=5_000, lo_open=True)),
            _vec3(lim.vec("max_accel_mm_s2", 3, lo=0.0, hi=100_000, lo_open=True)),
            _vec3(lim.vec("max_jerk_mm_s3", 3, lo=0.0, hi=10_000_000, lo_open=True)),
        ),
        timing=TimingModel(
            planner=tim.str_("planner", "stop", choices=("stop", "junction_deviation", "square_corner")),
            junction_deviation_mm=tim.float_("junction_deviation_mm", 0.01, lo=0.0, hi=10, lo_open=True),
            square_corner_velocity_mm_s=tim.float_("square_corner_velocity_mm_s", 5.0, lo=0.0, hi=1000, lo_open=True),
            source=tim.str_("source", ""),
            stop_segments=tim.str_("stop_segments", "jerk_limited", choices=("jerk_limited", "trapezoid")),
            max_path_velocity_mm_s=tim.float_("max_path_velocity_mm_s", 0.0, lo=0.0, hi=5_000),
            rapid_path_mm_min=rapid_feed if tim.bool_("rapids_at_feed", False) else 0.0,
            junction_acceleration=tim.str_("junction_acceleration", "axes", choices=("axes", "block")),
            stop_delay_s=tim.float_("stop_delay_s", 0.0, lo=0.0, hi=10),
        ),
        work_offset=wo_mode,
        work_offset_mm=_vec3(wo.vec("machine_mm", 3, [0.0, 0.0, 0.0], lo=-10_000, hi=10_000)),
        serial=Serial(
            baud=ser.int_("baud", 115200, lo=300, hi=4_000_000),
            flow_control=ser.str_("flow_control", "none", choices=("none", "rtscts", "xonxoff")),
            rx_buffer_bytes=ser.int_("rx_buffer_bytes", 128, lo=16, hi=1_000_000),
            max_in_flight=ser.int_("max_in_flight", 1, lo=1, hi=64),
            protocol=ser.str_("protocol", "ok-per-line", choices=("char-count", "ok-per-line")),
            checksums=ser.bool_("checksums", False),
        ),
        source=where,
        extends=extends,
        sense=sense,
    )
    for t in (m, env, grid, st, mo, lim, tool, vac, wo, ser, tim):
        t.done()
    top.done()
    _check_consistency(prof)
    return prof


def _sense(vac: Table, dialect: Dialect, confirm: bool) -> Sense | None:
    """``[vacuum.sense]``, checked against the dialect's ``[vacuum_sense.*]`` ways to read a switch."""
    if not vac.has("sense"):
        return None
    t = vac.sub("sense", keys=PROFILE_KEYS["vacuum.sense"])
    ways = dialect.sense or {}
    if not ways:
        raise vac.fail("sense", f"dialect {dialect.name} ({dialect.path}) has no way to read a vacuum switch "
                                "(no [vacuum_sense.*] table); remove the table")
    if confirm:
        raise vac.fail("sense", "vacuum.confirm waits for the switch and [vacuum.sense] checks it and retries: use "
                                "one of them (remove confirm = true)")
    method = t.str_("method", next(iter(ways)) if len(ways) == 1 else None, choices=tuple(ways))
    way = ways[method]
    raw = t.data.get("input", way.inputs[0] if len(way.inputs) == 1 else None)
    if raw is None:
        raise t.fail("input", f"is required: which input the switch is wired to ({', '.join(way.inputs) or 'a name'})")
    t.used.add("input")
    if isinstance(raw, bool) or not isinstance(raw, int | str) or not _PARAM.match(str(raw)):
        raise t.fail("input", f"must be a plain name or number, got {raw!r}")
    if way.inputs and str(raw) not in way.inputs:
        raise t.fail("input", f"{raw!r} is not an input {dialect.name} can read this way; use one of "
                              f"{', '.join(way.inputs)}")
    if way.how == "program" and not isinstance(raw, int):
        raise t.fail("input", "is the number of the digital input (motion.digital-in-NN), e.g. 0")
    sense = Sense(
        method=method, input=str(raw),
        held_when=t.str_("held_when", "active", choices=("active", "inactive")),
        retries=t.int_("retries", 2, lo=0, hi=10),
        poll_s=t.float_("poll_s", 0.15, lo=0.05, hi=1.0),
        timeout_s=t.float_("timeout_s", 2.0, lo=0.0, hi=60, lo_open=True),
    )
    t.done()
    return sense


def _vec3(v: tuple[float, ...]) -> tuple[float, float, float]:
    return (v[0], v[1], v[2])


def _check_consistency(p: MachineProfile) -> None:
    (x0, x1), (y0, y1), (z0, z1) = p.envelope_mm
    if not (z0 <= p.clearance_mm <= z1):
        raise ProfileError(
            f"{p.source}: key 'motion.clearance_mm' = {p.clearance_mm:g} lies outside the Z envelope [{z0:g}, {z1:g}]"
        )
    ox, oy, oz = p.grid_origin_mm
    if not (x0 <= ox <= x1 and y0 <= oy <= y1 and z0 <= oz <= z1):
        raise ProfileError(f"{p.source}: key 'grid.origin_mm' {list(p.grid_origin_mm)} lies outside the envelope")
    if p.clearance_mode != "fixed" and p.clearance_margin_mm < p.approach_mm:
        raise ProfileError(
            f"{p.source}: key 'motion.clearance_margin_mm' ({p.clearance_margin_mm:g}) must be at least "
            f"motion.approach_mm ({p.approach_mm:g}) so descents start above the approach point"
        )
    if p.clearance_mode == "overlap" and p.travel != "xy":
        raise ProfileError(
            f"{p.source}: key 'motion.clearance_mode' = 'overlap' climbs and travels on straight 3-D lines; "
            "it needs motion.travel = 'xy' (set it, or use clearance_mode 'adaptive')"
        )
    if p.tool_footprint_mm > p.part_mm + 1e-9:
        raise ProfileError(
            f"{p.source}: key 'tool.footprint_mm' = {p.tool_footprint_mm:g} is wider than a part "
            f"(grid.part_mm = {p.part_mm:g}): a carried part would no longer shield the gripper above it, and the "
            "gripper could not reach into a gap a part fits; use parts at least as wide as the gripper"
        )
    if p.home_at_start and not p.dialect.home:
        raise ProfileError(
            f"{p.source}: key 'motion.home_at_start' is true but dialect {p.dialect.name} ({p.dialect.path}) has no "
            "'program.home' lines; home the machine yourself before the job and set it to false"
        )
    if p.approach_feed_mm_min / 60.0 > max(p.limits.max_velocity_mm_s) * 1.0001:
        raise ProfileError(f"{p.source}: key 'motion.approach_feed_mm_min' exceeds every axis' max velocity")


# ---------------------------------------------------------------------------- loading


def search_dirs(kind: str, extra: tuple[Path, ...] = ()) -> list[Path]:
    """Folders searched for ``kind`` (``machines``/``postprocessors``): user folders first.

    A user folder that does not exist is an error (ProfileError naming the option or the
    environment variable), never skipped: a typo would silently fall back to the bundled
    profiles of the same name."""
    env = ENV_MACHINES if kind == "machines" else ENV_DIALECTS
    option = "--machines-dir" if kind == "machines" else "--dialects-dir"
    for d in extra:
        if not d.is_dir():
            raise ProfileError(f"{option} {d}: no such folder; create it or give the folder of your "
                               f"{'profiles' if kind == 'machines' else 'dialects'}")
    from_env = [Path(p) for p in os.environ.get(env, "").split(os.pathsep) if p]
    for d in from_env:
        if not d.is_dir():
            raise ProfileError(f"{env} names {d}: no such folder; fix the variable or unset it")
    return [*extra, *from_env, data_dir(kind)]


def find_file(kind: str, name: str, extra: tuple[Path, ...] = ()) -> Path | None:
    if not re.fullmatch(r"[A-Za-z0-9_.\-]+", name):
        return None
    for d in search_dirs(kind, extra):
        p = d / f"{name}.toml"
        if p.is_file():
            return p
    return None


def list_profiles(extra: tuple[Path, ...] = ()) -> list[tuple[str, Path]]:
    """``(name, path)`` of every visible profile; a user profile shadows a bundled one."""
    seen: dict[str, Path] = {}
    for d in search_dirs("machines", extra):
        if d.is_dir():
            for p in sorted(d.glob("*.toml")):
                seen.setdefault(p.stem, p)
    return sorted(seen.items())


def load_dialect(name: str, extra: tuple[Path, ...] = (), where: str = "") -> Dialect:
    """The dialect called ``name``; ``where`` (the profile naming it) goes into the error."""
    p = find_file("postprocessors", name, extra)
    if p is None:
        known = sorted({q.stem for d in search_dirs("postprocessors", extra) if d.is_dir() for q in d.glob("*.toml")})
        head = f"{where}: key 'machine.dialect' names " if where else ""
        raise ProfileError(f"{head}unknown dialect {name!r}; known: {', '.join(known)} (or put {name}.toml in a "
                           "--dialects-dir folder)")
    return load_dialect_file(p)


def _read_toml(p: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ProfileError(f"{p}: cannot be read ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{p}: invalid TOML ({exc})") from exc


def load_profile(
    name_or_path: str,
    machines_dirs: tuple[Path, ...] = (),
    dialect_dirs: tuple[Path, ...] = (),
) -> MachineProfile:
    """Find, merge (``extends``) and validate a profile by name or path."""
    as_path = Path(name_or_path)
    if as_path.suffix == ".toml" and as_path.is_file():
        path: Path | None = as_path
    else:
        path = find_file("machines", name_or_path, machines_dirs)
    if path is None:
        known = ", ".join(n for n, _ in list_profiles(machines_dirs))
        raise ProfileError(f"unknown machine {name_or_path!r}; known: {known} (see `pnpcam machines`)")
    doc = _read_toml(path)
    chain = [str(path)]
    merged = doc
    base_name = doc.get("extends")
    first_base = base_name if isinstance(base_name, str) else None
    while base_name is not None:
        if not isinstance(base_name, str):
            raise ProfileError(f"{chain[-1]}: key 'extends' must be a profile name")
        if base_name == Path(chain[-1]).stem and find_file("machines", base_name, machines_dirs) is None:
            raise ProfileError(f"{chain[-1]}: key 'extends' names the profile itself ({base_name!r}); a profile "
                               "extends another one: name a profile `pnpcam machines` lists, or remove the key")
        bp = find_file("machines", base_name, machines_dirs)
        if bp is None:
            raise ProfileError(f"{chain[-1]}: key 'extends' names unknown machine {base_name!r}")
        if str(bp) in chain:
            raise ProfileError(f"{path}: 'extends' chain loops: {' -> '.join([*chain, str(bp)])}")
        chain.append(str(bp))
        base = _read_toml(bp)
        merged = deep_merge(base, merged)
        base_name = base.get("extends")
    machine = merged.get("machine")
    dname = machine.get("dialect") if isinstance(machine, dict) else None
    if not isinstance(dname, str):
        raise ProfileError(f"{path}: missing required key 'machine.dialect'")
    merged = dict(merged)
    merged.pop("extends", None)
    where = str(path)
    if len(chain) > 1 and find_file("postprocessors", dname, dialect_dirs) is None:
        where = next((c for c in chain if _names_dialect(c)), where)  # the file the error is in
    return profile_from_dict(merged, str(path), load_dialect(dname, dialect_dirs, where), first_base)


def _names_dialect(path: str) -> bool:
    """Whether the profile file at ``path`` itself sets ``machine.dialect``."""
    m = _read_toml(Path(path)).get("machine")
    return isinstance(m, dict) and "dialect" in m
