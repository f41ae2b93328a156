"""Reply faults as a separate device on a noisy line makes them: seeded, independent, from the first reply.

:class:`ReplyFaults` is a fault model for an emulator's replies: each reply, from the first
one the emulator ever makes (the driver's opening ping and control-table reads included), is
dropped, corrupted or cut short with the given probabilities, drawn from its own
``random.Random(seed)`` in the order the replies are made. Nothing in it knows about the
driver: a retry is one more reply with its own draw, as it would be on a real bus, where the
noise does not care which attempt it hits.

- *dropped*: the whole reply is not sent (a pty buffers what is written, so a lost reply is one
  never written);
- *corrupted*: one byte of it, anywhere (header, id, length, error, parameters or CRC), is
  replaced by another value, as a noise burst on the wire leaves it: its CRC then fails, but
  where the byte lands decides how the receiver fails (a garbled header is no packet at all, a
  garbled length makes it wait for bytes that never come, or stop early and leave a tail);
- *truncated*: only the first 1 … n-1 bytes are sent (the sender browned out, a cable moved).

``gonio emulate --faults corrupt=0.2,drop=0.1`` puts a model on every Dynamixel bus of the
virtual bench (:func:`parse_faults`).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any

#: The fault kinds, in the order a uniform draw assigns them.
KINDS = ("drop", "corrupt", "truncate")


@dataclass(frozen=True)
class ReplyFaults:
    """Probabilities of a reply being dropped, corrupted or truncated, and the seed of their draws.

    Raises
    ------
    ValueError
        A rate outside [0, 1], rates adding up to more than 1, or a seed that is not an integer.
    """

    corrupt: float = 0.0
    drop: float = 0.0
    truncate: float = 0.0
    seed: int | None = 0

    def __post_init__(self) -> None:
        rates = (self.corrupt, self.drop, self.truncate)
        if not all(isinstance(r, (int, float)) and not isinstance(r, bool) and 0.0 <= r <= 1.0 for r in rates) \
                or sum(rates) > 1.0 + 1e-12:
            raise ValueError(f"reply faults: corrupt {self.corrupt!r}, drop {self.drop!r}, truncate {self.truncate!r} "
                             "must be probabilities adding up to at most 1")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)):
            raise ValueError(f"reply faults: seed {self.seed!r} must be an integer")

    @property
    def active(self) -> bool:
        return self.corrupt + self.drop + self.truncate > 0.0

    def draws(self) -> "FaultDraws":
        """A stream of this model's seeded draws (a device that needs its own stream gets a
        model of its own seed: ``dataclasses.replace(model, seed=...)``)."""
        return FaultDraws(self, self.seed)

    def describe(self) -> str:
        parts = [f"{k}={getattr(self, k):g}" for k in ("corrupt", "drop", "truncate") if getattr(self, k)]
        return ",".join(parts + [f"seed={self.seed}"]) if parts else "none"


class FaultDraws:
    """One device's stream of fault draws (not thread-safe: the emulator holds its lock)."""

    def __init__(self, model: ReplyFaults, seed: int | None):
        self.model = model
        self._rng = random.Random(seed)

    def kind(self) -> str | None:
        """'drop', 'corrupt', 'truncate' or None for the next reply."""
        m = self.model
        u = self._rng.random()
        edge = 0.0
        for kind in KINDS:
            edge += getattr(m, kind)
            if u < edge:
                return kind
        return None

    def apply(self, kind: str, raw: bytes) -> bytes:
        """The bytes a reply of this ``kind`` of fault puts on the wire (b"" when dropped)."""
        if kind == "drop" or not raw:
            return b""
        if kind == "corrupt":
            at = self._rng.randrange(len(raw))
            out = bytearray(raw)
            out[at] ^= self._rng.randrange(1, 256)  # another value, never the same one
            return bytes(out)
        if kind == "truncate":
            return raw[:self._rng.randrange(1, len(raw))] if len(raw) > 1 else b""
        raise ValueError(f"unknown fault kind {kind!r}; expected one of {KINDS}")


def parse_faults(text: str, *, flag: str = "--faults") -> ReplyFaults:
    """``"corrupt=0.2,drop=0.1"`` (any of corrupt, drop, truncate as probabilities, and seed as
    an integer; the rest 0, seed 0) as a :class:`ReplyFaults`; ValueError naming ``flag``."""
    values: dict[str, Any] = {}  # ReplyFaults' keywords: probabilities (float) and the seed (int)
    for item in (p.strip() for p in text.split(",")):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in ("corrupt", "drop", "truncate", "seed"):
            raise ValueError(f"{flag} {text!r}: expected KEY=VALUE pairs separated by commas, KEY one of corrupt, "
                             f"drop, truncate, seed (e.g. corrupt=0.2,drop=0.1), got {item!r}")
        if key in values:
            raise ValueError(f"{flag} {text!r}: {key} is given twice")
        try:
            number = int(value) if key == "seed" else float(value)
        except ValueError:
            what = "an integer" if key == "seed" else "a probability between 0 and 1"
            raise ValueError(f"{flag} {text!r}: {key} must be {what}, got {value.strip()!r}") from None
        if key != "seed" and not (math.isfinite(number) and 0.0 <= number <= 1.0):
            raise ValueError(f"{flag} {text!r}: {key} must be a probability between 0 and 1, got {value.strip()!r}")
        values[key] = number
    try:
        return ReplyFaults(**values)
    except ValueError as exc:
        raise ValueError(f"{flag} {text!r}: {str(exc).removeprefix('reply faults: ')}") from None
