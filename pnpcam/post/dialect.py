"""Post-processor dialects: what a firmware accepts, as validated data.

A dialect file (``postprocessors/NAME.toml``, reference in ``docs/dialects.md``) describes the
program frame, number and comment format, dwell units, work-offset codes and the vacuum
switching methods the firmware's default build accepts.  Vacuum lines are lists of words;
the ``$name`` at the end of a word (``S$power``, ``PIN=$pin``) is replaced by the machine profile's vacuum parameter ``name`` (a number or
a plain identifier) — the only substitution there is, no templates are evaluated.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pnpcam.errors import DialectError
from pnpcam.tomlschema import Table

_WORD = re.compile(r"^([A-Za-z0-9_.=+\-]*)(\$[a-z_][a-z0-9_]*)?$")


@dataclass(frozen=True)
class VacuumMethod:
    """One way to switch the vacuum.

    Attributes:
        on, off: lines, each a tuple of words (``$param`` words substituted from the profile).
        sync_before: lines emitted before ``on``/``off`` so the switch waits for motion to end
            (e.g. Marlin ``M400``); empty when the firmware already executes it in order.
        params: parameter names the method needs from the profile.
        source: where the behaviour is documented.
    """

    on: tuple[tuple[str, ...], ...]
    off: tuple[tuple[str, ...], ...]
    sync_before: tuple[tuple[str, ...], ...]
    params: tuple[str, ...]
    source: str


@dataclass(frozen=True)
class VacuumConfirm:
    """How the firmware waits for a vacuum sensor after switching the vacuum on.

    Attributes:
        wait: lines, each a tuple of words (``$param`` words from the profile's vacuum params),
            that wait for the sensor (LinuxCNC ``M66 … L3 Q…``; Marlin ``M226 P… S1``).
        on_fail: literal lines run after the wait (LinuxCNC: stop the program when the wait
            timed out); empty when the wait itself never gives up (Marlin ``M226``).  ``$move``
            becomes the move number (LinuxCNC O-word labels must be unique).
        params: parameter names ``wait`` needs from the profile.
        source: where the behaviour is documented.
    """

    wait: tuple[tuple[str, ...], ...]
    on_fail: tuple[str, ...]
    params: tuple[str, ...]
    source: str


@dataclass(frozen=True)
class VacuumSense:
    """How the firmware reads a vacuum switch (one ``[vacuum_sense.NAME]`` table of a dialect;
    a profile picks one with ``[vacuum.sense] method``).

    Attributes:
        how: ``"status"`` (the streamer reads a letter of a status-report field: GRBL ``Pn:P``),
            ``"query"`` (the streamer sends ``query`` and reads the state from the answer:
            Marlin ``M119``, Klipper ``QUERY_BUTTON``) or ``"program"`` (the program waits,
            retries and aborts itself: LinuxCNC ``M66`` and O-words).
        inputs: the names the profile's ``input`` may take (empty: any plain identifier).
        field, letter: ``status``: the status-report field (``Pn``) and the letter it shows
            while the input is active (``P``).
        query: ``query``: the lines sent to read the input (``$input`` substituted); the
            firmware answers them after every earlier motion ran (``M400`` first).
        answer: ``query``: a regular expression (``$input`` substituted, escaped) matching the
            answer line; group 1 is the state word.
        active: ``query``: the state word while the input is active (``TRIGGERED``, ``PRESSED``).
        wait_active, wait_inactive: ``program``: the line that waits up to ``$timeout`` s for the
            input to go active / inactive (``$input``, ``$timeout`` substituted).
        failed: ``program``: the condition that is true when the wait timed out (``#5399 LT 0``).
        source: where the behaviour is documented (firmware file and function, or manual page).
    """

    how: str
    inputs: tuple[str, ...]
    field: str
    letter: str
    query: tuple[str, ...]
    answer: str
    active: str
    wait_active: str
    wait_inactive: str
    failed: str
    source: str


@dataclass(frozen=True)
class Link:
    """How the firmware talks over the serial link (the dialect's ``[link]`` table).

    Answer patterns are prefixes of a controller line (case-sensitive, as the firmware prints
    them); :func:`pnpcam.stream.answers.classify` turns a line into an answer kind with them.

    Attributes:
        ok, error, alarm, reset, resend, busy, halt, unknown_command: answer prefixes.
        sync: first words of lines the firmware answers only after every earlier motion has
            run (GRBL M8/M9/G4 …, Marlin/Klipper M400): their ``ok`` proves execution.
        feed_hold, cycle_start, status, soft_reset: realtime bytes ("" = the firmware has none).
        position_kept: alarms after which the machine position is still valid (GRBL ALARM:2).
        unlock: a line that clears an alarm lock without homing (GRBL ``$X``), "" = none.
        error_ok: the firmware answers ``ok`` after an error line as well (Klipper).
        source: where these facts are documented.
    """

    ok: tuple[str, ...] = ("ok",)
    error: tuple[str, ...] = ("error:", "Error:")
    alarm: tuple[str, ...] = ()
    reset: tuple[str, ...] = ()
    resend: tuple[str, ...] = ()
    busy: tuple[str, ...] = ()
    halt: tuple[str, ...] = ("!!",)
    unknown_command: tuple[str, ...] = ()
    sync: tuple[str, ...] = ()
    feed_hold: str = ""
    cycle_start: str = ""
    status: str = ""
    soft_reset: str = ""
    position_kept: tuple[str, ...] = ()
    unlock: str = ""
    error_ok: bool = False
    source: str = ""


@dataclass(frozen=True)
class Dialect:
    """A firmware's G-code dialect (see module doc)."""

    name: str
    firmware: str
    description: str
    decimals: int
    line_numbers: bool
    line_number_step: int
    comment: str  # "paren" or "semicolon"
    preamble: tuple[str, ...]
    postamble: tuple[str, ...]
    rapid_needs_feed: bool
    feed_required: bool  # a G1 before any F is an error in this firmware (GRBL error:22, LinuxCNC)
    one_command_per_line: bool  # the firmware runs only a line's first G/M code (Marlin, Klipper)
    home: tuple[str, ...]  # lines that home the machine (profiles with motion.home_at_start emit them)
    home_first: bool  # the homing lines go before every other line (GRBL: G-code is locked until homed)
    stream_alone: tuple[str, ...]  # first words of lines streamed alone (GRBL: EEPROM writes stop its serial RX)
    dwell_word: str
    dwell_units: str  # "s" or "ms"
    work_offset_set: tuple[str, ...]  # e.g. ("G10", "L2", "P1"); empty = cannot set
    work_offset_select: str  # e.g. "G54"; empty = none
    sync_end: tuple[str, ...]  # lines that wait for all motion before the program ends
    vacuum: dict[str, VacuumMethod]
    accepted: tuple[str, ...]  # G/M codes the firmware's default build accepts
    sources: tuple[str, ...]
    path: str
    #: what a controller answer means, e.g. ("error:9", "G-code locked …"): shown when streaming stops
    messages: tuple[tuple[str, str], ...] = ()
    #: waiting for a vacuum sensor after "vacuum on", if the firmware can (``[vacuum_confirm]``)
    confirm: VacuumConfirm | None = None
    #: how the firmware answers on the serial link (``[link]``)
    link: Link = Link()
    #: ways to read a vacuum switch (``[vacuum_sense.NAME]``), by name
    sense: dict[str, VacuumSense] | None = None


def _lines(t: Table, k: str) -> tuple[tuple[str, ...], ...]:
    raw = t.str_list(k, [])
    out = []
    for line in raw:
        words = tuple(line.split())
        for w in words:
            if not w or not _WORD.match(w):
                raise t.fail(k, f"word {w!r} is not a plain G-code word or $parameter")
        out.append(words)
    return tuple(out)


def dialect_from_dict(doc: dict[str, Any], where: str) -> Dialect:
    """Validate a parsed dialect document.  Raises DialectError naming file and key."""
    top = Table(doc, where, DialectError)
    d = top.sub("dialect", required=True)
    fmt = top.sub("format")
    prog = top.sub("program")
    dwell = top.sub("dwell", required=True)
    wo = top.sub("work_offset")
    vac = top.sub("vacuum", required=True)
    methods: dict[str, VacuumMethod] = {}
    for mname in list(vac.data):
        m = vac.sub(mname)
        on, off = _lines(m, "on"), _lines(m, "off")
        if not on or not off:
            raise m.fail("on", "a vacuum method needs both 'on' and 'off' lines")
        sync = _lines(m, "sync_before")
        params = tuple(sorted({w.split("$", 1)[1] for line in on + off for w in line if "$" in w}))
        methods[mname] = VacuumMethod(on, off, sync, params, m.str_("source"))
        m.done()
    vac.done()
    messages = _messages(top.sub("messages"))
    confirm = None
    if top.has("vacuum_confirm"):
        vc = top.sub("vacuum_confirm")
        wait = _lines(vc, "wait")
        if not wait:
            raise vc.fail("wait", "needs at least one line")
        cparams = tuple(sorted({w.split("$", 1)[1] for line in wait for w in line if "$" in w}))
        on_fail = vc.str_list("on_fail", [])
        for line in on_fail:
            if "$" in line.replace("$move", ""):
                raise vc.fail("on_fail", f"{line!r}: the only substitution here is $move (the move number)")
        confirm = VacuumConfirm(wait, on_fail, cparams, vc.str_("source"))
        vc.done()
    link = _link(top.sub("link"))
    sense = _sense(top.sub("vacuum_sense"))
    dialect = Dialect(
        name=d.str_("name"),
        firmware=d.str_("firmware"),
        description=d.str_("description", ""),
        decimals=fmt.int_("decimals", 3, lo=0, hi=6),
        line_numbers=fmt.bool_("line_numbers", False),
        line_number_step=fmt.int_("line_number_step", 10, lo=1, hi=1000),
        comment=fmt.str_("comment", "paren", choices=("paren", "semicolon")),
        preamble=prog.str_list("preamble", []),
        postamble=prog.str_list("postamble", []),
        rapid_needs_feed=prog.bool_("rapid_needs_feed", False),
        feed_required=prog.bool_("feed_required", False),
        one_command_per_line=prog.bool_("one_command_per_line", False),
        home=prog.str_list("home", []),
        home_first=prog.bool_("home_first", False),
        stream_alone=tuple(w.upper() for w in prog.str_list("stream_alone", [])),
        dwell_word=dwell.str_("word", "P", choices=("P", "S")),
        dwell_units=dwell.str_("units", choices=("s", "ms")),
        work_offset_set=tuple(wo.str_("set", "").split()),
        work_offset_select=wo.str_("select", ""),
        sync_end=prog.str_list("sync_end", []),
        vacuum=methods,
        accepted=tuple(w.upper() for w in d.str_list("accepted")),
        sources=d.str_list("sources", []),
        path=where,
        messages=messages,
        confirm=confirm,
        link=link,
        sense=sense or None,
    )
    for t in (d, fmt, prog, dwell, wo):
        t.done()
    top.done()
    _check_accepted(dialect)
    _check_modes(dialect)
    return dialect


_SENSE_KEYS = {
    "status": ("how", "inputs", "field", "letter", "source"),
    "query": ("how", "inputs", "query", "answer", "active", "source"),
    "program": ("how", "inputs", "wait_active", "wait_inactive", "failed", "source"),
}


def _sense(t: Table) -> dict[str, VacuumSense]:
    """``[vacuum_sense.NAME]`` tables: how the firmware reads a vacuum switch."""
    out: dict[str, VacuumSense] = {}
    for name in list(t.data):
        m = t.sub(name)
        how = m.str_("how", choices=tuple(_SENSE_KEYS))
        for k in m.data:
            if k not in _SENSE_KEYS[how]:
                raise m.fail(k, f"is not a key of a '{how}' sense (keys: {', '.join(_SENSE_KEYS[how])})")
        if how == "query":
            try:
                re.compile(m.str_("answer").replace("$input", "x"))
            except re.error as exc:
                raise m.fail("answer", f"is not a regular expression ({exc})") from exc
        out[name] = VacuumSense(
            how=how, inputs=m.str_list("inputs", []),
            field=m.str_("field") if how == "status" else "", letter=m.str_("letter") if how == "status" else "",
            query=m.str_list("query") if how == "query" else (),
            answer=m.str_("answer") if how == "query" else "", active=m.str_("active") if how == "query" else "",
            wait_active=m.str_("wait_active") if how == "program" else "",
            wait_inactive=m.str_("wait_inactive") if how == "program" else "",
            failed=m.str_("failed") if how == "program" else "",
            source=m.str_("source"))
        m.done()
    t.done()
    return out


_REALTIME = {"": "", "!": "!", "~": "~", "?": "?", "ctrl-x": "\x18"}


def _link(t: Table) -> Link:
    """``[link]``: answer prefixes, sync codes and realtime bytes; defaults where absent."""
    base = Link()

    def prefixes(k: str, default: tuple[str, ...]) -> tuple[str, ...]:
        return t.str_list(k, list(default))

    def rt(k: str) -> str:
        return _REALTIME[t.str_(k, "", choices=tuple(_REALTIME))]

    if t.data:
        t.str_("source")  # required when the table is there: where the behaviour is documented
    link = Link(
        ok=prefixes("ok", base.ok), error=prefixes("error", base.error), alarm=prefixes("alarm", base.alarm),
        reset=prefixes("reset", base.reset), resend=prefixes("resend", base.resend),
        busy=prefixes("busy", base.busy), halt=prefixes("halt", base.halt),
        unknown_command=prefixes("unknown_command", base.unknown_command),
        sync=tuple(w.upper() for w in t.str_list("sync", [])),
        feed_hold=rt("feed_hold"), cycle_start=rt("cycle_start"), status=rt("status"),
        soft_reset=rt("soft_reset"), position_kept=t.str_list("position_kept", []),
        unlock=t.str_("unlock", ""),
        error_ok=t.bool_("error_ok", False),
        source=t.str_("source", ""),
    )
    t.done()
    return link


_ANSWER = re.compile(r"^[A-Za-z!]+:\d+$")


def _messages(t: Table) -> tuple[tuple[str, str], ...]:
    """``[messages]``: ``source`` plus ``"error:N" = "meaning"`` entries (answers as the
    controller prints them)."""
    out = []
    if t.data:
        t.str_("source")  # where the codes are documented (required when there are messages)
    for k in sorted(t.data, key=lambda a: (a.split(":")[0], int(a.split(":")[1]) if _ANSWER.match(a) else 0)):
        if k == "source":
            continue
        if not _ANSWER.match(k):
            raise t.fail(k, "must be a controller answer like \"error:9\" or \"ALARM:2\"")
        text = t.str_(k)
        if not text.strip():
            raise t.fail(k, "must not be empty")
        out.append((k, text))
    t.done()
    return tuple(out)


def _check_accepted(dl: Dialect) -> None:
    """Every G/M code the dialect itself emits must be in its ``accepted`` list."""
    lines: list[tuple[str, ...]] = [tuple(x.split()) for x in dl.preamble + dl.postamble + dl.sync_end + dl.home]
    for m in dl.vacuum.values():
        lines += list(m.on + m.off + m.sync_before)
    if dl.confirm is not None:
        lines += list(dl.confirm.wait)
    if dl.work_offset_set:
        lines.append(dl.work_offset_set)
    if dl.work_offset_select:
        lines.append((dl.work_offset_select,))
    lines += [("G0",), ("G1",), ("G4",)]
    for words in lines:
        for w in words:
            code = w.upper()
            if re.fullmatch(r"[GM]\d+(\.\d+)?", code) and _norm(code) not in {_norm(a) for a in dl.accepted}:
                raise DialectError(
                    f"{dl.path}: emits {code} but 'dialect.accepted' does not list it for {dl.firmware}"
                )


#: codes that change how the coordinates pnpcam writes (absolute millimetres) are read
_BREAKING = {"G91": "relative distances", "G20": "inches", "G70": "inches"}


def _check_modes(dl: Dialect) -> None:
    """No line the dialect adds may switch to relative distances or inches: every coordinate of
    the program is written absolute in millimetres."""
    for key, lines in (("program.preamble", dl.preamble), ("program.home", dl.home),
                       ("program.sync_end", dl.sync_end)):
        for line in lines:
            for w in line.upper().split():
                if re.fullmatch(r"G\d+(\.\d+)?", w) and _norm(w) in _BREAKING:
                    raise DialectError(
                        f"{dl.path}: key '{key}' line {line!r} sets {_norm(w)} ({_BREAKING[_norm(w)]}), but pnpcam "
                        "writes every coordinate absolute in millimetres (G90 G21): remove it from the dialect"
                    )


def _norm(code: str) -> str:
    letter, num = code[0], code[1:]
    return letter + (str(float(num)).rstrip("0").rstrip(".") if "." in num else str(int(num)))


def load_dialect_file(path: Path) -> Dialect:
    """Read and validate one dialect file (resource loading)."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DialectError(f"{path}: cannot be read ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise DialectError(f"{path}: invalid TOML ({exc})") from exc
    return dialect_from_dict(doc, str(path))
