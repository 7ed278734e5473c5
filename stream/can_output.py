"""Each record as one classic CAN frame, message SIWNET_FRICTION of stream/siwnet.dbc, E2E-protected,
and, in a run that reports wheel tracks, a second frame SIWNET_FRICTION_TRACKS beside it.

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

SIWNET_FRICTION_TRACKS (0x3A1, layout version 1): the same E2E Profile 1 protection with a
data ID of its own and its own counter, sent right after SIWNET_FRICTION for every record of
a run whose model and camera file have wheel tracks (runtime/track_outputs.py), never in
another run. Its counter is the record number modulo 15 too, so a receiver can pair the two.

    bits   signal          scale        notes
    0-7    CRC                          E2E Profile 1 CRC8 over its data ID and bytes 1-7
    8-11   COUNTER                      E2E Profile 1 counter: the record number modulo 15
    12-15  STATUS          as above     2 (error) also when an estimate carries no track numbers
    16-23  FRICTION_LEFT   0.004        255: not available
    24-31  LOWER_LEFT      0.004        rounded down: the sent interval holds the computed one
    32-39  UPPER_LEFT      0.004        rounded up
    40-47  FRICTION_RIGHT  0.004
    48-55  LOWER_RIGHT     0.004
    56-63  UPPER_RIGHT     0.004

Six numbers and a status fill the 8 bytes at 8 bits each; the per-track sigma is not sent
(the interval says what a receiver needs of it).
"""

from __future__ import annotations

import math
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


TRACKS_MESSAGE_ID = 0x3A1  # SIWNET_FRICTION_TRACKS in siwnet.dbc
TRACKS_LAYOUT_VERSION = 1
TRACK_SCALE = 0.004
TRACK_LARGEST = 250
# (track, record field, start bit): 8 bits each, scale TRACK_SCALE, 255 not available
TRACK_SIGNALS = tuple(
    (track, name, 16 + 24 * k + 8 * j)
    for k, track in enumerate(("left", "right"))
    for j, name in enumerate(("friction", "lower", "upper"))
)
MESSAGE_NAMES = {MESSAGE_ID: "SIWNET_FRICTION", TRACKS_MESSAGE_ID: "SIWNET_FRICTION_TRACKS"}


def dbc_data_id(path: Path = DBC_PATH, message_id: int = MESSAGE_ID) -> int:
    """The E2E data ID the DBC gives a message (attribute E2E_DataID): the default of its option."""
    found = re.search(rf'^BA_ "E2E_DataID" BO_ {message_id} (\d+);', path.read_text(encoding="ascii"), re.MULTILINE)
    if found is None:
        raise OutputError(f"{path} gives {MESSAGE_NAMES.get(message_id, message_id)} no E2E_DataID attribute")
    return int(found.group(1))


DEFAULT_DATA_ID = dbc_data_id()
DEFAULT_TRACKS_DATA_ID = dbc_data_id(message_id=TRACKS_MESSAGE_ID)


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


def _track_raw(name: str, number: float | None) -> int:
    """One track number in steps of TRACK_SCALE: the interval's bounds rounded outwards."""
    if number is None or not math.isfinite(number):
        return NOT_AVAILABLE_8
    steps = round(number / TRACK_SCALE, 6)  # 0.2 / 0.004 is 50.000000000000004: not a step more
    raw = math.floor(steps) if name == "lower" else math.ceil(steps) if name == "upper" else round(steps)
    return min(max(raw, 0), TRACK_LARGEST)


def pack_tracks(record: StreamRecord) -> bytearray:
    """The 8 data bytes of SIWNET_FRICTION_TRACKS for a record of a run with tracks, CRC and counter still 0.

    A record with numbers whose estimate has no track numbers (a fused result) says error: the
    whole-ROI numbers of the first frame are never passed off as a track's.
    """
    tracks = record.estimate.tracks if record.estimate is not None else None
    status = record.status
    if status in (OK, LATE) and (tracks is None or any(track not in tracks for track, _, _ in TRACK_SIGNALS)):
        status, tracks = ERROR, None
    value = STATUS_CODES[status] << 12
    for track, name, start in TRACK_SIGNALS:
        number = getattr(tracks[track], name) if tracks is not None else None
        value |= _track_raw(name, number) << start
    return bytearray(value.to_bytes(8, "little"))


def protected_frame(record: StreamRecord, data_id: int = DEFAULT_DATA_ID, tracks: bool = False) -> bytes:
    """The frame's data with the E2E Profile 1 header: counter = seq mod 15, then the CRC8.

    tracks: SIWNET_FRICTION_TRACKS (give its data ID) instead of SIWNET_FRICTION.
    """
    from e2e.p01 import E2E_P01_DATAID_BOTH, e2e_p01_protect

    data = pack_tracks(record) if tracks else pack_record(record)
    data[1] |= record.seq % COUNTER_MODULUS
    e2e_p01_protect(data, data_id, data_id_mode=E2E_P01_DATAID_BOTH, increment_counter=False)
    return bytes(data)


def check_data_id(data_id: int) -> int:
    """ValueError unless data_id fits E2E Profile 1's 16 bits."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"{data_id}: an E2E Profile 1 data ID is 0 to 65535 (0xFFFF)")
    return data_id


class CanOutput:
    """Sends each record on a python-can bus (socketcan by default; `virtual` for tests).

    tracks: the run reports wheel tracks, so each record also goes as SIWNET_FRICTION_TRACKS
    under tracks_data_id (which must differ from data_id: E2E tells the messages apart by it).
    """

    def __init__(
        self,
        channel: str,
        interface: str = "socketcan",
        data_id: int = DEFAULT_DATA_ID,
        tracks: bool = False,
        tracks_data_id: int = DEFAULT_TRACKS_DATA_ID,
    ):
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
        self.tracks = tracks
        self.tracks_data_id = check_data_id(tracks_data_id)
        if tracks and self.tracks_data_id == self.data_id:
            raise OutputError(
                f"the E2E data ID {data_id:#06x} is given to both SIWNET_FRICTION and SIWNET_FRICTION_TRACKS; "
                "each message needs a data ID of its own"
            )
        try:
            self.bus = can.Bus(channel=channel, interface=interface)
        except Exception as error:  # python-can raises CanError, OSError or ImportError by interface
            reason = " ".join(str(error).split()) or type(error).__name__
            raise OutputError(f"cannot open CAN channel {channel!r} on interface {interface!r}: {reason}") from None
        self.failures = 0

    def send(self, record: StreamRecord) -> None:
        sent = self._send(MESSAGE_ID, protected_frame(record, self.data_id))
        if self.tracks:
            sent &= self._send(TRACKS_MESSAGE_ID, protected_frame(record, self.tracks_data_id, tracks=True))
        self.failures += not sent  # a record with a frame lost counts once

    def _send(self, message_id: int, data: bytes) -> bool:
        message = self._can.Message(arbitration_id=message_id, data=data, is_extended_id=False)
        try:
            self.bus.send(message, timeout=0.01)
        except self._can.CanError:
            return False  # bus off or queue full: this frame is lost, the next one may go through
        return True

    def close(self) -> None:
        self.bus.shutdown()
