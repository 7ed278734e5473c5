"""Each record as one classic CAN frame, message SIWNET_FRICTION of stream/siwnet.dbc.

The frame is packed here in a few lines of integer arithmetic, so sending needs only
python-can (the optional `[can]` extra); the DBC file describes the same layout for the
consumers' tools, and the tests decode what is sent with cantools from that file.

    bits   signal      scale            notes
    0-9    FRICTION    0.001            1023: not available (status error or stale)
    10-19  LOWER       0.001            lower bound of the 90% interval
    20-29  UPPER       0.001            upper bound
    30-39  SIGMA       0.001
    40-43  STATUS      0 ok, 1 late, 2 error, 3 stale
    44-47  COUNTER     the record number modulo 16
    48-55  FRAME_AGE   10 ms            254: 2540 ms or more; 255: not available
    56-63  DROPPED     frames           255: 255 or more
"""

from __future__ import annotations

from pathlib import Path

from siwnet.regular_files import OutputError
from siwnet.stream.health import ERROR, LATE, OK, STALE
from siwnet.stream.records import StreamRecord

DBC_PATH = Path(__file__).resolve().with_name("siwnet.dbc")
MESSAGE_ID = 0x3A0  # SIWNET_FRICTION in siwnet.dbc
STATUS_CODES = {OK: 0, LATE: 1, ERROR: 2, STALE: 3}
NOT_AVAILABLE_10 = 0x3FF
FRAME_AGE_NOT_AVAILABLE = 0xFF
# (record field, start bit, length in bits, scale)
NUMBER_SIGNALS = (("friction", 0, 10, 0.001), ("lower", 10, 10, 0.001), ("upper", 20, 10, 0.001),
                  ("sigma", 30, 10, 0.001))


def pack_record(record: StreamRecord) -> bytes:
    """The 8 data bytes of SIWNET_FRICTION for a record (little-endian signals, as in the DBC)."""
    value = 0
    for name, start, length, scale in NUMBER_SIGNALS:
        number = getattr(record.estimate, name, None)
        raw = NOT_AVAILABLE_10 if number is None else min(max(round(number / scale), 0), 1000)
        value |= raw << start
    value |= STATUS_CODES[record.status] << 40
    value |= (record.seq % 16) << 44
    age = FRAME_AGE_NOT_AVAILABLE if record.age_ms is None else min(max(round(record.age_ms / 10.0), 0), 254)
    value |= age << 48
    value |= min(record.dropped, 255) << 56
    return value.to_bytes(8, "little")


class CanOutput:
    """Sends each record on a python-can bus (socketcan by default; `virtual` for tests)."""

    def __init__(self, channel: str, interface: str = "socketcan"):
        try:
            import can
        except ImportError:
            raise OutputError("CAN output needs python-can, which is not installed: pip install 'siwnet[can]'") from None
        self._can = can
        try:
            self.bus = can.Bus(channel=channel, interface=interface)
        except Exception as error:  # python-can raises CanError, OSError or ImportError by interface
            reason = " ".join(str(error).split()) or type(error).__name__
            raise OutputError(f"cannot open CAN channel {channel!r} on interface {interface!r}: {reason}") from None
        self.failures = 0

    def send(self, record: StreamRecord) -> None:
        message = self._can.Message(arbitration_id=MESSAGE_ID, data=pack_record(record), is_extended_id=False)
        try:
            self.bus.send(message, timeout=0.01)
        except self._can.CanError:
            self.failures += 1  # bus off or queue full: this record is lost, the next one may go through

    def close(self) -> None:
        self.bus.shutdown()
