"""Finding bundled data: machine profiles, post-processor dialects and sample structures.

In an installed wheel these live in ``pnpcam/_data/{machines,postprocessors,samples}``; in a
source checkout they are the top-level folders of the repository.  This module and the CLI
are the only places that touch the file system for bundled data.
"""

from __future__ import annotations

from pathlib import Path

from pnpcam.errors import InputError

_PKG = Path(__file__).resolve().parent


def data_dir(kind: str) -> Path:
    """Directory of bundled ``kind`` (``machines``, ``postprocessors`` or ``samples``)."""
    installed = _PKG / "_data" / kind
    if installed.is_dir():
        return installed
    return _PKG.parent / kind


SAMPLE_NAMES = ("wall", "pyramid", "starfish", "cube", "igloo", "castle", "stairs", "eiger")


def sample_path(name: str) -> Path | None:
    """Path of the bundled sample mesh called ``name`` (case-insensitive), or None."""
    key = name.lower()
    if key == "mountain":
        key = "eiger"
    if key not in SAMPLE_NAMES:
        return None
    p = data_dir("samples") / f"{key}.stl"
    return p if p.is_file() else None


def bundled_sample(name: str) -> Path:
    """Path of the bundled sample called ``name``; :class:`~pnpcam.errors.InputError` naming the
    samples there are when there is none (for scripts and tests that need one)."""
    p = sample_path(name)
    if p is None:
        raise InputError(f"no bundled sample called {name!r}: the samples are {', '.join(SAMPLE_NAMES)}")
    return p


def resolve_structure(arg: str) -> Path:
    """A structure argument: an existing path, else a sample name.  Caller checks existence."""
    p = Path(arg)
    if p.exists():
        return p
    s = sample_path(arg)
    return s if s is not None else p
