"""Each record as one classic CAN frame, message SIWNET_FRICTION of stream/siwnet.dbc, E2E-protected.

The frame is packed here in a few lines of integer arithmetic and protected with AUTOSAR E2E
Profile 1 (the `autosar-e2e` library: CRC8 in byte 0, the counter in byte 1's low nibble,
data ID mode BOTH), so sending needs python-can and autosar-e2e (the optional `[can]`
extra); the DBC file describes the same layout for the consumers' tools, and the tests
decode what is sent with cantools from that file and check it with autosar-e2e.

Layout version 2 (the DBC's LayoutVersion; version 1 had no CRC and the numbers from bit 0):

    bits   signal      scale            notes
    0-7    CRC                          E2E Profile 1 CRC8 over the data ID and bytes 1-7
    8-11   COUNTER                      E2E Profile 1 counter: the record number modulo 15
    12-15  STATUS      0 ok, 1 late, 2 error, 3 stale
    16-25  FRICTION    0.001            1023: not available (status error or stale)
    26-35  LOWER       0.001            lower bound of the 90% interval
    36-45  UPPER       0.001            upper bound
    46-53  SIGMA       0.004            255: not available
    54-61  FRAME_AGE   10 ms            254: 2540 ms or more; 255: not available
    62-63  DROPPED     frames           3: 3 or more
"""

from __future__ import annotations

import re
from pathlib import Path

from siwnet.regular_files import OutputError
from siwnet.stream.health import ERROR, LATE, OK, STALE
from siwnet.stream.records import StreamRecord

DBC_PATH = Path(__file__).resolve().with_name("siwnet.dbc")
MESSAGE_ID = 0x3A0  # SIWNET_FRICTION in siwnet.dbc
LAYOUT_VERSION = 2
COUNTER_MODULUS = 15  # E2E Profile 1 counts 0-14; 15 is invalid
STATUS_CODES = {OK: 0, LATE: 1, ERROR: 2, STALE: 3}
NOT_AVAILABLE_10 = 0x3FF
NOT_AVAILABLE_8 = 0xFF
# (record field, start bit, length in bits, scale, largest value)
NUMBER_SIGNALS = (
    ("friction", 16, 10, 0.001, 1000),
    ("lower", 26, 10, 0.001, 1000),
    ("upper", 36, 10, 0.001, 1000),
    ("sigma", 46, 8, 0.004, 250),
)


def dbc_data_id(path: Path = DBC_PATH) -> int:
    """The E2E data ID the DBC gives SIWNET_FRICTION (attribute E2E_DataID): the default of --can-data-id."""
    found = re.search(rf'^BA_ "E2E_DataID" BO_ {MESSAGE_ID} (\d+);', path.read_text(encoding="ascii"), re.MULTILINE)
    if found is None:
        raise OutputError(f"{path} gives SIWNET_FRICTION no E2E_DataID attribute")
    return int(found.group(1))


DEFAULT_DATA_ID = dbc_data_id()


def pack_record(record: StreamRecord) -> bytearray:
    """The 8 data bytes of SIWNET_FRICTION for a record, CRC and counter still 0 (little-endian signals)."""
    value = STATUS_CODES[record.status] << 12
    for name, start, length, scale, largest in NUMBER_SIGNALS:
        number = getattr(record.estimate, name, None)
        raw = (1 << length) - 1 if number is None else min(max(round(number / scale), 0), largest)
        value |= raw << start
    age = NOT_AVAILABLE_8 if record.age_ms is None else min(max(round(record.age_ms / 10.0), 0), 254)
    value |= age << 54
    value |= min(record.dropped, 3) << 62
    return bytearray(value.to_bytes(8, "little"))


def protected_frame(record: StreamRecord, data_id: int = DEFAULT_DATA_ID) -> bytes:
    """The frame's data with the E2E Profile 1 header: counter = seq mod 15, then the CRC8."""
    from e2e.p01 import E2E_P01_DATAID_BOTH, e2e_p01_protect

    data = pack_record(record)
    data[1] |= record.seq % COUNTER_MODULUS
    e2e_p01_protect(data, data_id, data_id_mode=E2E_P01_DATAID_BOTH, increment_counter=False)
    return bytes(data)


def check_data_id(data_id: int) -> int:
    """ValueError unless data_id fits E2E Profile 1's 16 bits."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"{data_id}: an E2E Profile 1 data ID is 0 to 65535 (0xFFFF)")
    return data_id


class CanOutput:
    """Sends each record on a python-can bus (socketcan by default; `virtual` for tests)."""

    def __init__(self, channel: str, interface: str = "socketcan", data_id: int = DEFAULT_DATA_ID):
        try:
            import can
            import e2e.p01  # noqa: F401  (checked here, so that a missing library stops the start)
        except ImportError as error:
            raise OutputError(
                f"CAN output needs python-can and autosar-e2e ({error.name} is not installed): "
                "pip install 'siwnet[can]'"
            ) from None
        self._can = can
        self.data_id = check_data_id(data_id)
        try:
            self.bus = can.Bus(channel=channel, interface=interface)
        except Exception as error:  # python-can raises CanError, OSError or ImportError by interface
            reason = " ".join(str(error).split()) or type(error).__name__
            raise OutputError(f"cannot open CAN channel {channel!r} on interface {interface!r}: {reason}") from None
        self.failures = 0

    def send(self, record: StreamRecord) -> None:
        message = self._can.Message(
            arbitration_id=MESSAGE_ID, data=protected_frame(record, self.data_id), is_extended_id=False
        )
        try:
            self.bus.send(message, timeout=0.01)
        except self._can.CanError:
            self.failures += 1  # bus off or queue full: this record is lost, the next one may go through

    def close(self) -> None:
        self.bus.shutdown()
