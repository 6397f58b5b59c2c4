"""A tiny strict reader for declarative TOML tables: every key is typed, unknown keys are
rejected, and every error names the file and the dotted key.  Used by machine profiles and
post-processor dialects (data only, never code)."""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from typing import Any, TypeVar

T = TypeVar("T")


class Table:
    """A view on one TOML table that records which keys were read.

    ``err`` is the exception class to raise; ``where`` is ``"file.toml: [section]"``;
    ``keys``, when given, are every key the table may hold: a missing required key is then
    reported with the misspelt key that stands for it (``unknown key 'clearence_mm' — did you
    mean 'clearance_mm'?``), which a reader of keys one at a time cannot tell from a valid one.
    """

    def __init__(self, data: Any, where: str, err: type[Exception], prefix: str = "",
                 keys: Iterable[str] | None = None) -> None:
        if not isinstance(data, dict):
            raise err(f"{where}: key {prefix or '(top)'} must be a table")
        self.data: dict[str, Any] = data
        self.where = where
        self.err = err
        self.prefix = prefix
        self.used: set[str] = set()
        self.keys = None if keys is None else frozenset(keys)

    def _typo_of(self, k: str) -> str | None:
        """The key of this table that is not a valid one and looks most like ``k``."""
        if self.keys is None:
            return None
        unknown = [x for x in self.data if x not in self.keys]
        close = difflib.get_close_matches(k, unknown, n=1, cutoff=0.75)
        return close[0] if close else None

    def key(self, k: str) -> str:
        return f"{self.prefix}.{k}" if self.prefix else k

    def fail(self, k: str, msg: str) -> Exception:
        return self.err(f"{self.where}: key {self.key(k)!r}: {msg}")

    def has(self, k: str) -> bool:
        return k in self.data

    def _get(self, k: str, default: Any, required: bool) -> Any:
        self.used.add(k)
        if k not in self.data:
            if required:
                typo = self._typo_of(k)
                if typo is not None:
                    raise self.err(f"{self.where}: unknown key {self.key(typo)!r} — did you mean {k!r}? "
                                   f"(the required key {self.key(k)!r} is missing)")
                raise self.err(f"{self.where}: missing required key {self.key(k)!r}")
            return default
        return self.data[k]

    def str_(self, k: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        v = self._get(k, default, default is None)
        if not isinstance(v, str):
            raise self.fail(k, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(k, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def bool_(self, k: str, default: bool | None = None) -> bool:
        v = self._get(k, default, default is None)
        if not isinstance(v, bool):
            raise self.fail(k, f"must be true or false, got {v!r}")
        return v

    def int_(self, k: str, default: int | None = None, *, lo: int | None = None, hi: int | None = None) -> int:
        v = self._get(k, default, default is None)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(k, f"must be an integer, got {v!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.fail(k, f"must be in [{lo}, {hi}], got {v}")
        return v

    def float_(self, k: str, default: float | None = None, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False) -> float:
        v = self._get(k, default, default is None)
        return self._num(k, v, lo, hi, lo_open)

    def _num(self, k: str, v: Any, lo: float | None, hi: float | None, lo_open: bool) -> float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(k, f"must be a finite number, got {v!r}")
        f = float(v)
        if lo is not None and (f < lo or (lo_open and f == lo)):
            raise self.fail(k, f"must be {'>' if lo_open else '≥'} {lo:g}, got {f:g}")
        if hi is not None and f > hi:
            raise self.fail(k, f"must be ≤ {hi:g}, got {f:g} (absurd for a real machine)")
        return f

    def vec(self, k: str, n: int, default: list[float] | None = None, *, lo: float | None = None,
            hi: float | None = None, lo_open: bool = False) -> tuple[float, ...]:
        v = self._get(k, default, default is None)
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(k, f"must be a list of {n} numbers, got {v!r}")
        return tuple(self._num(k, x, lo, hi, lo_open) for x in v)

    def str_list(self, k: str, default: list[str] | None = None) -> tuple[str, ...]:
        v = self._get(k, default, default is None)
        if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
            raise self.fail(k, f"must be a list of strings, got {v!r}")
        return tuple(v)

    def sub(self, k: str, required: bool = False, keys: Iterable[str] | None = None) -> Table:
        v = self._get(k, {}, required)
        return Table(v, self.where, self.err, self.key(k), keys)

    def subtables(self, k: str) -> dict[str, Table]:
        t = self.sub(k)
        out = {}
        for name in t.data:
            out[name] = t.sub(name)
        return out

    def done(self) -> None:
        """Raise on any key that was never read (unknown keys are rejected)."""
        assert self.keys is None or self.used <= self.keys, f"undeclared keys {sorted(self.used - self.keys)}"
        extra = sorted(set(self.data) - self.used)
        if extra:
            close = difflib.get_close_matches(extra[0], sorted(self.keys or self.used), n=1, cutoff=0.75)
            raise self.err(
                f"{self.where}: unknown key {self.key(extra[0])!r}"
                + (f" — did you mean {close[0]!r}?" if close else "")
                + (f" (and {len(extra) - 1} more)" if len(extra) > 1 else "")
                + "; check the spelling against the reference in docs/"
            )


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``, tables merged recursively (used by ``extends``)."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out
