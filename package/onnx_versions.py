"""Which onnxruntime releases open which ONNX model: its IR version and opsets, read from the file.

An onnxruntime release opens models up to the newest ONNX IR version and ai.onnx opset it
knows; a newer model is refused at load time ("Unsupported model IR version"). The export
stamps every model with the lowest IR version its opset needs (siwnet.export.ir_version),
and the runtime names the oldest release that opens a model it cannot open
(siwnet.runtime.session). The model's versions are read here from the protobuf wire format
itself, a few top-level fields of ModelProto, so that the deployment side needs no onnx;
`fields` is the one protobuf reader (the self-test's graph hash reads the graph with it too).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

# onnxruntime release (major, minor) -> (newest IR version, newest ai.onnx opset) it opens,
# measured by benchmarks/ort_versions.py (2026-12-17) on the newest patch release of each
# minor version pip offers for CPython 3.11, and on 1.15.0 (docs/deployment.md).
ONNXRUNTIME_OPENS = {
    (1, 15): (9, 18),
    (1, 16): (9, 19),
    (1, 17): (9, 20),
    (1, 18): (10, 21),
    (1, 19): (10, 21),
    (1, 20): (10, 21),
    (1, 21): (10, 22),
    (1, 22): (10, 22),
    (1, 23): (11, 23),
    (1, 24): (13, 25),
    (1, 25): (13, 26),
    (1, 26): (13, 26),
    (1, 27): (13, 26),
    (1, 28): (13, 26),
    (1, 29): (13, 26),
    (1, 30): (13, 26),
    (1, 31): (13, 26),
    (1, 32): (14, 28),
}
STANDARD_DOMAINS = ("", "ai.onnx")

# ModelProto's field numbers (onnx/onnx.proto) and the protobuf wire types.
_IR_VERSION, _OPSET_IMPORT = 1, 8
_DOMAIN, _VERSION = 1, 2
_VARINT, _FIXED64, _LENGTH, _FIXED32 = 0, 1, 2, 5


class ModelFileError(ValueError):
    """The bytes are not an ONNX ModelProto (its top-level fields do not parse)."""


@dataclass(frozen=True)
class ModelVersions:
    """The versions an ONNX model is stamped with."""

    ir_version: int
    opsets: dict[str, int]  # domain ("" is ai.onnx) -> opset version

    @property
    def opset(self) -> int:
        """The ai.onnx opset (0 when the model imports none)."""
        return max((v for d, v in self.opsets.items() if d in STANDARD_DOMAINS), default=0)

    def describe(self) -> str:
        return f"ONNX IR version {self.ir_version}, opset {self.opset}"


def release_of(version: str) -> tuple[int, int] | None:
    """(major, minor) of an onnxruntime version string ("1.16.3", "1.20.0+cu121"), or None."""
    found = re.match(r"(\d+)\.(\d+)", version)
    return (int(found.group(1)), int(found.group(2))) if found else None


def release_opens(release: tuple[int, int], versions: ModelVersions) -> bool | None:
    """Whether that onnxruntime release opens a model of these versions; None when the table does
    not know the release (newer than its last row, or older than its first)."""
    limits = ONNXRUNTIME_OPENS.get(release)
    if limits is None:
        return None
    newest_ir, newest_opset = limits
    return versions.ir_version <= newest_ir and versions.opset <= newest_opset


def oldest_release(versions: ModelVersions) -> tuple[int, int] | None:
    """The oldest onnxruntime release in the table that opens a model of these versions, or None."""
    return next((release for release in sorted(ONNXRUNTIME_OPENS) if release_opens(release, versions)), None)


def read_versions(model: str | Path | bytes) -> ModelVersions:
    """IR version and opset imports of an ONNX model file (or serialised model), read from
    its top-level protobuf fields. ModelFileError when it is not a ModelProto; OSError when
    the file cannot be read."""
    data = model if isinstance(model, bytes) else Path(model).read_bytes()
    ir_version, opsets = None, {}
    for field, value in fields(data):
        if field == _IR_VERSION and isinstance(value, int):
            ir_version = value
        elif field == _OPSET_IMPORT and isinstance(value, memoryview):
            domain, version = _opset_id(value)
            opsets[domain] = version
    if ir_version is None:
        raise ModelFileError("no IR version")
    return ModelVersions(ir_version, opsets)


def fields(data: bytes | memoryview) -> Iterator[tuple[int, int | memoryview]]:
    """(field number, value) of each field of one serialised protobuf message: an int for a
    varint, a view of the bytes for a length-delimited field (a string or a sub-message);
    fixed-width fields are skipped. ModelFileError for bytes that are no protobuf."""
    view = memoryview(data)
    position = 0
    while position < len(view):
        key, position = _varint(view, position)
        field, wire = key >> 3, key & 7
        if wire == _VARINT:
            value, position = _varint(view, position)
            yield field, value
        elif wire == _LENGTH:
            length, position = _varint(view, position)
            if position + length > len(view):
                raise ModelFileError("a field runs past the end of the file")
            yield field, view[position : position + length]
            position += length
        elif wire in (_FIXED64, _FIXED32):
            position += 8 if wire == _FIXED64 else 4
        else:
            raise ModelFileError(f"unexpected protobuf wire type {wire}")


def _opset_id(data: memoryview) -> tuple[str, int]:
    """OperatorSetIdProto: domain (1, string), version (2, int64)."""
    domain, version = "", 0
    for field, value in fields(data):
        if field == _VERSION and isinstance(value, int):
            version = value
        elif field == _DOMAIN and isinstance(value, memoryview):
            domain = bytes(value).decode("utf-8", "replace")
    return domain, version


def _varint(view: memoryview, position: int) -> tuple[int, int]:
    """The varint at position and the position after it."""
    value = shift = 0
    while True:
        if position >= len(view):
            raise ModelFileError("the file ends inside a number")
        byte = view[position]
        position += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, position
        shift += 7
        if shift > 63:
            raise ModelFileError("a number longer than 64 bits")
