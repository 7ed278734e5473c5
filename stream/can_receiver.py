"""The receiving ECU's side of SIWNET_FRICTION and SIWNET_FRICTION_TRACKS: the E2E Profile 1 check
with its counter state machine, and the signals decoded.

autosar-e2e's `e2e_p01_check` says whether one frame's CRC (over the data ID and the data)
and counter value are valid; whether frames were repeated or lost needs the previous
counter, which this receiver keeps, with the statuses of AUTOSAR's E2E_P01CheckStatusType:

    receiver = E2eReceiver()              # one per message: E2eReceiver(DEFAULT_TRACKS_DATA_ID) for tracks
    status = receiver.check(frame.data)   # OK, then signals = decode(frame.arbitration_id, frame.data)

Simplified from AUTOSAR: no synchronisation phase after a wrong sequence (the next frame in
sequence is OK again). Used by the tests and as a reference for a consumer.
"""

from __future__ import annotations

from siwnet.stream.can_output import (
    COUNTER_MODULUS,
    DEFAULT_DATA_ID,
    MESSAGE_ID,
    NOT_AVAILABLE_8,
    NUMBER_SIGNALS,
    STATUS_CODES,
    TRACK_SCALE,
    TRACK_SIGNALS,
    TRACKS_MESSAGE_ID,
)

INITIAL = "INITIAL"  # the first valid frame: nothing to compare its counter with
OK = "OK"  # the next counter value
OK_SOME_LOST = "OKSOMELOST"  # a few frames lost, within max_delta_counter
REPEATED = "REPEATED"  # the same counter again: a stuck sender or a duplicate
WRONG_SEQUENCE = "WRONGSEQUENCE"  # more frames lost than max_delta_counter allows
WRONG_CRC = "WRONGCRC"  # corrupted, another data ID, or counter 15: use nothing of it
USABLE = frozenset({INITIAL, OK, OK_SOME_LOST})


class E2eReceiver:
    """E2E Profile 1 check of successive SIWNET_FRICTION frames from one sender."""

    def __init__(self, data_id: int = DEFAULT_DATA_ID, max_delta_counter: int = 1):
        self.data_id = data_id
        self.max_delta_counter = max_delta_counter
        self.last_counter: int | None = None

    def check(self, data: bytes) -> str:
        from e2e.p01 import E2E_P01_DATAID_BOTH, e2e_p01_check

        if len(data) != 8 or not e2e_p01_check(bytearray(data), self.data_id, data_id_mode=E2E_P01_DATAID_BOTH):
            return WRONG_CRC
        counter = data[1] & 0x0F
        previous, self.last_counter = self.last_counter, counter
        if previous is None:
            return INITIAL
        delta = (counter - previous) % COUNTER_MODULUS
        if delta == 0:
            return REPEATED
        if delta == 1:
            return OK
        return OK_SOME_LOST if delta <= self.max_delta_counter else WRONG_SEQUENCE


STATUS_NAMES = {code: name for name, code in STATUS_CODES.items()}


def decode(message_id: int, data: bytes) -> dict[str, str | float | int | None]:
    """The signals of a SIWNET_FRICTION or SIWNET_FRICTION_TRACKS frame (check() it first), as the DBC
    names them in lower case (friction_left, ...); None where the frame says not available."""
    value = int.from_bytes(data, "little")
    signals: dict[str, str | float | int | None] = {
        "counter": value >> 8 & 0x0F,
        "status": STATUS_NAMES.get(value >> 12 & 0x0F, "unknown"),
    }
    if message_id == TRACKS_MESSAGE_ID:
        for track, name, start in TRACK_SIGNALS:
            raw = value >> start & 0xFF
            signals[f"{name}_{track}"] = None if raw == NOT_AVAILABLE_8 else round(raw * TRACK_SCALE, 3)
        return signals
    if message_id != MESSAGE_ID:
        raise ValueError(f"CAN ID {message_id:#x} is neither SIWNET_FRICTION nor SIWNET_FRICTION_TRACKS")
    for name, start, length, scale, _ in NUMBER_SIGNALS:
        raw = value >> start & ((1 << length) - 1)
        signals[name] = None if raw == (1 << length) - 1 else round(raw * scale, 3)
    age = value >> 54 & 0xFF
    signals["frame_age_ms"] = None if age == NOT_AVAILABLE_8 else age * 10
    signals["dropped"] = value >> 62 & 0x03
    return signals
