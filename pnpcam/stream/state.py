"""The streamer's one state machine (pure): states and the single transition function.

::

    handshake ─► streaming ─► done
        │            │
        │            ├─► holding ─► draining ─► recovering ─► failed
        │            └─────────────► draining ──────────────► failed
        └─► failed                  (any state may end in failed; holding is also entered
                                     from draining/recovering on a second Ctrl-C)

* **handshake**: waking the controller, reading its start-up chatter, pre-flight checks;
* **streaming**: sending program lines under the flow-control window and the barriers;
* **holding**: a feed hold was sent (motion stopped, nothing more is sent);
* **draining**: waiting until every line the controller accepted has run, so that nothing is
  left in its planner that a cycle start could run later;
* **recovering**: sending pnpcam's own, verified lines that set a held part down;
* **done** / **failed**: the run ended; the journal says how.
"""

from __future__ import annotations

import enum

from pnpcam.errors import StreamError


class State(enum.Enum):
    HANDSHAKE = "handshake"
    STREAMING = "streaming"
    HOLDING = "holding"
    DRAINING = "draining"
    RECOVERING = "recovering"
    DONE = "done"
    FAILED = "failed"


ALLOWED: dict[State, frozenset[State]] = {
    State.HANDSHAKE: frozenset({State.STREAMING, State.FAILED}),
    State.STREAMING: frozenset({State.HOLDING, State.DRAINING, State.DONE, State.FAILED}),
    State.HOLDING: frozenset({State.DRAINING, State.FAILED}),
    State.DRAINING: frozenset({State.RECOVERING, State.HOLDING, State.FAILED}),
    State.RECOVERING: frozenset({State.DRAINING, State.HOLDING, State.FAILED}),
    State.DONE: frozenset(),
    State.FAILED: frozenset(),
}


def transition(now: State, new: State) -> State:
    """``new`` if the machine may go from ``now`` to ``new``; StreamError otherwise (a bug)."""
    if new not in ALLOWED[now]:
        raise StreamError(f"internal: stream state {now.value} cannot go to {new.value}")
    return new
