"""Outputs never destroy anything (issue 21 §2): a table over the kinds of target an output
option can name, each with its exit code and the first line of its message, then the
all-or-nothing rule for the outputs of one command (program + plan + report), and ``-``."""

from __future__ import annotations

import errno
import json
import os
import shutil
import stat
import subprocess
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

import pnpcam.outputs as outputs
from pnpcam.cli import main
from pnpcam.errors import OutputError
from pnpcam.resources import bundled_sample

OLD = b"the old content\n"


def run(*args: str):
    return CliRunner().invoke(main, list(args))


def first_error_line(output: str) -> str:
    lines = [ln for ln in output.splitlines() if ln.startswith("pnpcam: error: ")]
    return lines[0] if lines else ""


@pytest.fixture(scope="module")
def plan_bytes(tmp_path_factory) -> bytes:
    """What ``pnpcam plan wall pyramid`` writes (the same bytes every time)."""
    out = tmp_path_factory.mktemp("ref") / "ref.json"
    assert run("plan", "wall", "pyramid", "-q", "-o", str(out)).exit_code == 0
    return out.read_bytes()


def _mount(where: Path, options: str) -> None:
    if shutil.which("mount") is None or (hasattr(os, "geteuid") and os.geteuid() != 0):
        pytest.skip("needs root and mount(8) for a small tmpfs")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"mount -t tmpfs is not permitted here: {r.stderr.strip()}")


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Callable[..., Path]]:
    """``tmpfs(size_k, files={name: bytes}, read_only=False)``: a small tmpfs (skipped where
    mounting is not permitted), unmounted at the end."""
    mounted: list[Path] = []

    def make(size_k: int, files: dict[str, bytes] | None = None, read_only: bool = False) -> Path:
        where = tmp_path / f"mnt{len(mounted)}"
        where.mkdir()
        _mount(where, f"size={size_k}k,mode=0755")
        mounted.append(where)
        for name, data in (files or {}).items():
            (where / name).write_bytes(data)
        if read_only:
            r = subprocess.run(["mount", "-o", "remount,ro", str(where)], capture_output=True, text=True)
            if r.returncode != 0:
                pytest.skip(f"cannot remount the tmpfs read-only: {r.stderr.strip()}")
        return where

    yield make
    for where in reversed(mounted):
        subprocess.run(["umount", str(where)], check=False)


def is_root() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0


# ------------------------------------------------------------------------------- the table


@dataclass
class Case:
    """One kind of target for ``pnpcam plan wall pyramid -o TARGET``.

    setup(tmp, tmpfs) makes the target and returns the -o argument; code and message are the
    expected exit code and a fragment of the first error line; check(tmp, target, plan, reader)
    asserts what is on disk afterwards (every existing file as it was, on failure).
    """

    name: str
    setup: Callable[[Path, Callable[..., Path]], str]
    code: int
    message: str
    check: Callable[[Path, str, bytes], None]


def _regular(tmp: Path, _m) -> str:
    p = tmp / "p.json"
    p.write_bytes(OLD)
    p.chmod(0o640)
    if is_root():
        os.chown(p, 1234, 4321)
    return str(p)


def _check_regular(tmp: Path, target: str, plan: bytes) -> None:
    st = os.stat(target)
    assert Path(target).read_bytes() == plan
    assert stat.S_IMODE(st.st_mode) == 0o640  # was 0644 whatever the old file's mode
    if is_root():
        assert (st.st_uid, st.st_gid) == (1234, 4321)
    assert sorted(x.name for x in tmp.iterdir()) == ["p.json"]  # no temporaries left


def _new(tmp: Path, _m) -> str:
    return str(tmp / "new.json")


def _check_new(tmp: Path, target: str, plan: bytes) -> None:
    assert Path(target).read_bytes() == plan
    assert sorted(x.name for x in tmp.iterdir()) == ["new.json"]


def _missing_dir(tmp: Path, _m) -> str:
    return str(tmp / "no" / "dir" / "p.json")


def _check_nothing(tmp: Path, target: str, plan: bytes) -> None:
    assert list(tmp.iterdir()) == []


def _symlink(tmp: Path, _m) -> str:
    real = tmp / "real.json"
    real.write_bytes(OLD)
    real.chmod(0o600)
    (tmp / "link.json").symlink_to("real.json")
    return str(tmp / "link.json")


def _check_symlink(tmp: Path, target: str, plan: bytes) -> None:
    assert os.readlink(target) == "real.json"  # still a link, to the same file
    assert (tmp / "real.json").read_bytes() == plan
    assert stat.S_IMODE((tmp / "real.json").stat().st_mode) == 0o600
    assert sorted(x.name for x in tmp.iterdir()) == ["link.json", "real.json"]


def _dangling(tmp: Path, _m) -> str:
    (tmp / "link.json").symlink_to("made.json")
    return str(tmp / "link.json")


def _check_dangling(tmp: Path, target: str, plan: bytes) -> None:
    assert os.readlink(target) == "made.json" and (tmp / "made.json").read_bytes() == plan


def _dangling_nowhere(tmp: Path, _m) -> str:
    (tmp / "link.json").symlink_to("gone/made.json")
    return str(tmp / "link.json")


def _check_link_only(tmp: Path, target: str, plan: bytes) -> None:
    assert [x.name for x in tmp.iterdir()] == ["link.json"] and os.path.islink(target)


def _loop(tmp: Path, _m) -> str:
    (tmp / "a").symlink_to("b")
    (tmp / "b").symlink_to("a")
    return str(tmp / "a")


def _check_loop(tmp: Path, target: str, plan: bytes) -> None:
    assert sorted(x.name for x in tmp.iterdir()) == ["a", "b"] and os.path.islink(target)


def _folder(tmp: Path, _m) -> str:
    (tmp / "d").mkdir()
    return str(tmp / "d")


def _check_folder(tmp: Path, target: str, plan: bytes) -> None:
    assert (tmp / "d").is_dir() and list((tmp / "d").iterdir()) == []


def _device(tmp: Path, _m) -> str:
    if not os.path.exists("/dev/null"):
        pytest.skip("no /dev/null")
    return "/dev/null"


def _check_device(tmp: Path, target: str, plan: bytes) -> None:
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)  # still the device, not a regular file
    assert not [n for n in os.listdir("/dev") if n.startswith(".null.")]  # no temporary beside it


def _readonly_file(tmp: Path, tmpfs) -> str:
    if is_root():  # root writes through permissions: a read-only mount instead
        return str(tmpfs(64, {"p.json": OLD}, read_only=True) / "p.json")
    p = tmp / "p.json"
    p.write_bytes(OLD)
    p.chmod(0o444)
    return str(p)


def _check_unchanged(tmp: Path, target: str, plan: bytes) -> None:
    assert Path(target).read_bytes() == OLD
    assert sorted(x.name for x in Path(target).parent.iterdir()) == ["p.json"]


def _readonly_dir(tmp: Path, tmpfs) -> str:
    if is_root():
        return str(tmpfs(64, {}, read_only=True) / "p.json")
    d = tmp / "ro"
    d.mkdir()
    d.chmod(0o555)
    return str(d / "p.json")


def _check_still_empty(tmp: Path, target: str, plan: bytes) -> None:
    folder = Path(target).parent
    assert list(folder.iterdir()) == []
    if not is_root():
        folder.chmod(0o755)  # leave tmp removable


def _same_as_input(tmp: Path, _m) -> str:
    p = tmp / "p.json"  # the plan command's source, given by path below
    shutil.copyfile(bundled_sample("wall"), p)
    return str(p)


def _check_input_kept(tmp: Path, target: str, plan: bytes) -> None:
    assert Path(target).read_bytes() == bundled_sample("wall").read_bytes()
    assert [x.name for x in tmp.iterdir()] == ["p.json"]


def _full_disk(tmp: Path, tmpfs) -> str:
    return str(tmpfs(64, {"p.json": OLD}) / "p.json")  # the plan is 144 kB


CASES = [
    Case("regular file (mode 0640, owner kept)", _regular, 0, "", _check_regular),
    Case("new file", _new, 0, "", _check_new),
    Case("missing folder", _missing_dir, 11, "/no/dir does not exist; create it first", _check_nothing),
    Case("symlink to a file", _symlink, 0, "", _check_symlink),
    Case("dangling symlink", _dangling, 0, "", _check_dangling),
    Case("dangling symlink into a missing folder", _dangling_nowhere, 11, "whose folder", _check_link_only),
    Case("symlink loop", _loop, 11, "Too many levels of symbolic links", _check_loop),
    Case("folder (click refuses it: a usage error)", _folder, 2, "is a directory", _check_folder),
    Case("device /dev/null", _device, 0, "", _check_device),
    Case("read-only file", _readonly_file, 11, "", _check_unchanged),
    Case("read-only folder", _readonly_dir, 11, "", _check_still_empty),
    Case("same as input", _same_as_input, 11, "refusing to write the plan onto the source", _check_input_kept),
    Case("full disk", _full_disk, 11, "No space left on device", _check_unchanged),
]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_plan_output_targets(case: Case, tmp_path: Path, tmpfs, plan_bytes: bytes):
    tmp = tmp_path / "t"
    tmp.mkdir()
    target = case.setup(tmp, tmpfs)
    source = target if case.name == "same as input" else "wall"
    r = run("plan", source, "pyramid", "-q", "-o", target)
    assert r.exit_code == case.code, r.output
    line = first_error_line(r.output)
    if case.code == 0:
        assert line == "" and f"wrote {target}" in r.output
    elif case.code == 2:
        assert f"Invalid value for '-o' / '--output': File '{target}' {case.message}" in r.output
    else:
        assert line.startswith(f"pnpcam: error: {target}: ") and case.message in line, line
        if case.name == "read-only file":
            assert ("is on a read-only file system; give another -o/--output" if is_root() else
                    "is read-only (mode 0444); make it writable") in line, line
        if case.name == "read-only folder":
            assert line.endswith(f"({'Read-only file system' if is_root() else 'Permission denied'}); "
                                 "nothing was written, existing files are as they were"), line
    case.check(tmp, target, plan_bytes)


def test_fifo_gets_a_plain_write(tmp_path: Path, plan_bytes: bytes):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got: list[bytes] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_bytes()), daemon=True)
    reader.start()
    r = run("plan", "wall", "pyramid", "-q", "-o", str(fifo))
    reader.join(timeout=60)
    assert r.exit_code == 0, r.output
    assert got == [plan_bytes]
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and [x.name for x in tmp_path.iterdir()] == ["pipe"]


def test_plan_to_stdout(plan_bytes: bytes):
    r = run("plan", "wall", "pyramid", "-o", "-")
    assert r.exit_code == 0, r.output
    assert r.stdout_bytes == plan_bytes and json.loads(r.stdout)["format"] == "pnpcam.plan/1"
    assert "strategy los" in r.stderr and "wrote standard output" in r.stderr


def test_same_input_by_hard_link_and_by_symlink(tmp_path: Path):
    mesh = tmp_path / "self.stl"
    shutil.copyfile(bundled_sample("pyramid"), mesh)
    before = mesh.read_bytes()
    os.link(mesh, tmp_path / "hard.stl")
    (tmp_path / "soft.stl").symlink_to("self.stl")
    for out in ("self.stl", "hard.stl", "soft.stl"):
        r = run("plan", str(mesh), "pyramid", "-q", "-o", str(tmp_path / out))
        assert r.exit_code == 11, r.output
        assert first_error_line(r.output) == (f"pnpcam: error: {tmp_path / out}: refusing to write the plan onto "
                                               f"the source {mesh} (the same file); give another -o/--output")
    # the destination too, and a bundled sample's own file
    r = run("plan", "wall", str(mesh), "-q", "-o", str(mesh))
    assert r.exit_code == 11 and "onto the destination" in r.output
    r = run("plan", "wall", "pyramid", "-q", "-o", str(bundled_sample("pyramid")))
    assert r.exit_code == 11 and "onto the destination" in r.output
    assert mesh.read_bytes() == before and bundled_sample("pyramid").read_bytes() == before


# ---------------------------------------------------------------------- build: all or nothing


def _old_job(tmp: Path) -> tuple[Path, Path]:
    prog, plan = tmp / "j.gcode", tmp / "j.plan.json"
    prog.write_bytes(b"old program\n")
    plan.write_bytes(b"old plan\n")
    return prog, plan


def test_build_to_a_device_writes_nothing_beside_it(tmp_path: Path):
    r = run("build", "wall", "pyramid", "-q", "-o", "/dev/null")
    assert r.exit_code == 0, r.output
    assert not os.path.lexists("/dev/null.plan.json") and stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert "note: no plan file: /dev/null is not a regular file" in r.stderr and "--plan-out" in r.stderr
    r = run("build", "wall", "pyramid", "-q", "-o", "/dev/null", "--plan-out", str(tmp_path / "p.json"))
    assert r.exit_code == 0 and json.loads((tmp_path / "p.json").read_text())["format"] == "pnpcam.plan/1"
    assert "note: no plan file" not in r.output


def test_build_to_stdout(tmp_path: Path):
    r = run("build", "wall", "pyramid", "-o", "-", "--plan-out", str(tmp_path / "j.plan.json"))
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("(pnpcam ") and "note: no plan file" not in r.output
    assert "verified:" in r.stderr and "verified:" not in r.stdout
    assert (tmp_path / "j.plan.json").exists() and [x.name for x in tmp_path.iterdir()] == ["j.plan.json"]
    # the program on disk is the same bytes
    assert run("build", "wall", "pyramid", "-q", "-o", str(tmp_path / "j.gcode")).exit_code == 0
    assert (tmp_path / "j.gcode").read_text() == r.stdout


@pytest.mark.parametrize("args, message", [
    (["-o", "-", "--plan-out", "-"], "would both go to standard output"),
    (["-o", "{t}/x", "--report", "{t}/x"], "the program (-o/--output {t}/x) and the report (--report) would be the same"),
    (["-o", "{t}/x.gcode", "--plan-out", "{t}/x.gcode"], "would be the same file"),
    (["-o", "{t}/wall.stl"], "refusing to write the program onto the source {t}/wall.stl"),
    (["-o", "{t}/j.gcode", "--report", "{t}/wall.stl"], "refusing to write the report onto the source"),
    (["-o", "{t}/wall.gcode", "--plan-out", "{t}/wall.stl"], "refusing to write the plan onto the source"),
    (["-o", "{t}/m.toml"], "refusing to write the program onto the machine profile {t}/m.toml"),
])
def test_build_refuses_clashes_before_the_work(tmp_path: Path, args: list[str], message: str):
    mesh = tmp_path / "wall.stl"
    shutil.copyfile(bundled_sample("wall"), mesh)
    from pnpcam.machine.profile import load_profile

    shutil.copyfile(load_profile("grbl-gantry").source, tmp_path / "m.toml")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    r = run("build", str(mesh), "pyramid", "-q", "-m", str(tmp_path / "m.toml"), *[a.format(t=tmp_path) for a in args])
    assert r.exit_code == 11, r.output
    assert message.format(t=tmp_path) in first_error_line(r.output), r.output
    assert "sequencing" not in r.output  # refused before the planning
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_build_on_a_full_disk_leaves_the_old_job(tmpfs):
    d = tmpfs(256, {"j.gcode": b"old program\n", "j.plan.json": b"old plan\n"})  # room for the plan, not the program
    r = run("build", "wall", "pyramid", "-q", "-o", str(d / "j.gcode"))
    assert r.exit_code == 11, r.output
    assert "No space left on device" in first_error_line(r.output)
    assert (d / "j.gcode").read_bytes() == b"old program\n" and (d / "j.plan.json").read_bytes() == b"old plan\n"
    assert sorted(x.name for x in d.iterdir()) == ["j.gcode", "j.plan.json"]


def test_build_when_a_temporary_cannot_be_written(tmp_path: Path, monkeypatch):
    """A fault-injecting writer: the second temporary file fails as on a full disk."""
    prog, plan = _old_job(tmp_path)
    real = os.fsync
    calls = []

    def failing(fd: int) -> None:
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(fd)

    monkeypatch.setattr(outputs.os, "fsync", failing)
    r = run("build", "wall", "pyramid", "-q", "-o", str(prog), "--report", str(tmp_path / "j.html"))
    assert r.exit_code == 11, r.output
    assert first_error_line(r.output).endswith("(No space left on device); nothing was written, existing files are "
                                                "as they were")
    assert prog.read_bytes() == b"old program\n" and plan.read_bytes() == b"old plan\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["j.gcode", "j.plan.json"]


@pytest.mark.parametrize("fail_at", [1, 2, 3])
@pytest.mark.parametrize("existing", [True, False])
def test_build_when_a_rename_fails_puts_the_others_back(tmp_path: Path, monkeypatch, fail_at: int, existing: bool):
    """The program, the plan and the report appear together or not at all: rename k fails,
    the k-1 already renamed are put back (the old files, or no file)."""
    if existing:
        _old_job(tmp_path)
        (tmp_path / "j.html").write_bytes(b"old report\n")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = os.replace
    finals: list[str] = []

    def failing(src, dst) -> None:
        if not Path(src).name.endswith(".old"):  # a temporary onto its output (not a put-back)
            finals.append(Path(dst).name)
            if len(finals) == fail_at:
                raise OSError(errno.EIO, os.strerror(errno.EIO))
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", failing)
    r = run("build", "wall", "pyramid", "-q", "-o", str(tmp_path / "j.gcode"), "--report", str(tmp_path / "j.html"))
    assert r.exit_code == 11, r.output
    assert len(finals) == fail_at
    what = {"j.gcode": "program", "j.plan.json": "plan", "j.html": "report"}[finals[-1]]
    assert first_error_line(r.output) == (f"pnpcam: error: {tmp_path / finals[-1]}: cannot write the {what} "
                                          "(Input/output error); nothing was written, existing files are as they were")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_failing_plain_write_puts_the_files_back(tmp_path: Path, monkeypatch):
    """A plain write (device, FIFO, stdout) comes after the renames; when it fails they are
    undone.  Here a target classified as a device is gone by the time it is written."""
    _old_job(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    prog, plan = outputs.prepare([(tmp_path / "j.gcode", "the program", "-o"), (tmp_path / "j.plan.json", "the plan", "-o")])
    gone = tmp_path / "gone" / "r.html"
    dev = outputs.Target("the report", str(gone), "--report", "special", gone)
    items = [(prog, b"new program\n"), (plan, b"new plan\n"), (dev, b"report")]
    monkeypatch.setattr(outputs, "prepare", lambda specs, inputs=(): [t for t, _ in items])
    with pytest.raises(OutputError, match=r"r\.html: cannot write the report \(.*\); the other outputs are as they were"):
        outputs.write_outputs(items)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


# ------------------------------------------------------------------- preview and report


def test_preview_and_report_follow_the_same_rules(tmp_path: Path):
    prog = tmp_path / "j.gcode"
    assert run("build", "wall", "pyramid", "-q", "-o", str(prog)).exit_code == 0
    plan = tmp_path / "j.plan.json"
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    for args, message in (
        (["preview", str(plan), "-o", str(plan)], "refusing to write the stage sheet onto the plan"),
        (["preview", str(prog), "--gif", str(prog)], "refusing to write the animation onto the program"),
        (["preview", str(plan), "-o", "-", "--gif", "-"], "would both go to standard output"),
        (["report", str(prog), "-o", str(prog)], "refusing to write the report onto the program"),
        (["report", str(prog), "-o", str(plan), "--no-verify"], "refusing to write the report onto the plan"),
    ):
        r = run(*args)
        assert r.exit_code == 11, (args, r.output)
        assert message in first_error_line(r.output), r.output
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    r = run("preview", str(plan), "-o", "-")
    assert r.exit_code == 0 and r.stdout_bytes[:8] == b"\x89PNG\r\n\x1a\n" and "wrote standard output" in r.stderr
    r = run("report", str(prog), "-o", "-", "--no-verify")
    assert r.exit_code == 0 and r.stdout.lstrip().lower().startswith("<!doctype html")
    assert "wrote standard output" in r.stderr
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_file_the_process_may_not_write_is_refused(tmp_path: Path, monkeypatch):
    """As a user (root writes through permissions, so here os.access plays the user): a 0444
    file is refused as open() would refuse it, and stays as it was."""
    p = tmp_path / "p.json"
    p.write_bytes(OLD)
    p.chmod(0o444)
    monkeypatch.setattr(outputs.os, "access", lambda path, mode: not (Path(path) == p and mode == os.W_OK))
    r = run("plan", "wall", "pyramid", "-q", "-o", str(p))
    assert r.exit_code == 11
    assert first_error_line(r.output) == (f"pnpcam: error: {p}: cannot write the plan: it is read-only (mode 0444); "
                                          "make it writable or give another -o/--output")
    assert p.read_bytes() == OLD and [x.name for x in tmp_path.iterdir()] == ["p.json"]


def test_ctrl_c_between_two_renames_puts_the_first_back(tmp_path: Path, monkeypatch):
    prog, plan = _old_job(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    targets = outputs.prepare([(prog, "the program", "-o"), (plan, "the plan", "-o")])
    real = os.replace
    calls: list[str] = []

    def interrupted(src, dst) -> None:
        calls.append(Path(dst).name)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(src, dst)

    monkeypatch.setattr(outputs.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        outputs.write_outputs([(targets[0], "new program\n"), (targets[1], "new plan\n")])
    monkeypatch.setattr(outputs.os, "replace", real)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


@settings(max_examples=60, deadline=None)
@given(existing=st.lists(st.booleans(), min_size=1, max_size=4),
       fail=st.one_of(st.none(), st.tuples(st.sampled_from(["fsync", "replace"]), st.integers(1, 4))))
def test_all_or_nothing_whatever_fails(existing: list[bool], fail: tuple[str, int] | None):
    """Any number of outputs, each an existing file or a new name, and a failure at any
    temporary file's fsync or any rename: afterwards every output is new, or every one is as
    it was (old bytes, or no file), with no temporary left."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        names = [folder / f"out{i}.txt" for i in range(len(existing))]
        for name, old in zip(names, existing, strict=True):
            if old:
                name.write_bytes(b"old " + name.name.encode())
        before = {p.name: p.read_bytes() for p in folder.iterdir()}
        targets = outputs.prepare([(n, f"output {i}", "-o") for i, n in enumerate(names)])
        calls = {"fsync": 0, "replace": 0}
        real = {"fsync": os.fsync, "replace": os.replace}

        def faulty(kind: str):
            def call(*args):
                calls[kind] += 1
                if fail is not None and fail[0] == kind and calls[kind] == fail[1] and not (
                        kind == "replace" and str(args[0]).endswith(".old")):
                    raise OSError(errno.EIO, "injected")
                return real[kind](*args)
            return call

        try:
            outputs.os.fsync = faulty("fsync")  # type: ignore[assignment]
            outputs.os.replace = faulty("replace")  # type: ignore[assignment]
            try:
                outputs.write_outputs([(t, b"new " + n.name.encode()) for t, n in zip(targets, names, strict=True)])
                failed = False
            except OutputError as exc:
                failed = True
                assert "injected" in str(exc)
        finally:
            outputs.os.fsync = real["fsync"]  # type: ignore[assignment]
            outputs.os.replace = real["replace"]  # type: ignore[assignment]
        after = {p.name: p.read_bytes() for p in folder.iterdir()}
        if failed:
            assert after == before
        else:
            assert after == {n.name: b"new " + n.name.encode() for n in names}


@pytest.mark.parametrize("args, code", [
    (["wall", "pyramid", "-m", "nope"], 6),
    (["wall", "pyramid", "--pitch", "2"], 7),
    (["missing.stl", "pyramid"], 3),
    (["wall", "pyramid", "verify-fails"], 8),
    (["wall", "pyramid", "--report", "{t}/no/r.html"], 11),
    (["wall", "pyramid", "--plan-out", "{t}/j.gcode"], 11),
])
def test_a_failing_build_leaves_the_previous_job(tmp_path: Path, monkeypatch, args: list[str], code: int):
    prog, _plan = _old_job(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    if "verify-fails" in args:
        import pnpcam.verify.simulate as sim

        real = sim.verify_program
        monkeypatch.setattr(sim, "verify_program", lambda text, prof, plan, **kw: real(text.replace("M9\n", "", 3), prof, plan, **kw))
        args = [a for a in args if a != "verify-fails"]
    r = run("build", *[a.format(t=tmp_path) for a in args], "-q", "-o", str(prog))
    assert r.exit_code == code, r.output
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
