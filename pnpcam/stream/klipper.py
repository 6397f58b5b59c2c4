"""Klipper (klippy/gcode.py): no handshake line, draining with ``M400`` (the same wait as
Marlin's, without line numbers, so no ``Resend:`` groups), ``!!`` errors answered with an ``ok``
too (the dialect's ``link.error_ok``), an MCU shutdown as ``!! Lost communication`` (a halt).
Klipper has no feed hold to empty."""

from __future__ import annotations

from pnpcam.stream import marlin
from pnpcam.stream.session import Controller, Session


def hello(s: Session) -> None:
    return None  # Klipper's host answers at once: nothing to synchronise


CONTROLLER = Controller("klipper", hello, marlin.drain, marlin.settle, marlin.no_empty)
