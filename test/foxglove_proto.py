"""Reads Foxglove's protobuf messages back in the tests, from the schema the SDK sends (no protobuf package needed).

A Foxglove channel's schema is a serialized google.protobuf.FileDescriptorSet; Proto(schema).decode(name,
payload) turns a message into a dict of field name -> value (lists for repeated fields), so a test can
check what a viewer would be shown rather than only that some bytes went out.
"""

from __future__ import annotations

import struct
from typing import Any, Iterator

_DOUBLE, _FLOAT, _BOOL, _STRING, _MESSAGE, _BYTES = 1, 2, 8, 9, 11, 12
_FIXED = {6: "<Q", 7: "<I", 15: "<i", 16: "<q"}  # fixed64, fixed32, sfixed32, sfixed64
_REPEATED = 3


def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = buf[i]
        value |= (b & 0x7F) << shift
        i, shift = i + 1, shift + 7
        if b < 0x80:
            return value, i


def _wire(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of each field of a serialized message."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = buf[i:i + 4], i + 4
        else:
            raise ValueError(f"wire type {wire} not supported")
        yield number, wire, value


class Proto:
    def __init__(self, descriptor_set: bytes) -> None:
        self.messages: dict[str, dict[int, tuple[str, int, str, bool]]] = {}
        for _, _, file in _wire(bytes(descriptor_set)):
            parts = list(_wire(file))
            package = next((v.decode() for n, _, v in parts if n == 2), "")
            for n, _, v in parts:
                if n == 4:
                    self._add(package, v)

    def _add(self, scope: str, message: bytes) -> None:
        name, fields = "", {}
        nested = []
        for n, _, v in _wire(message):
            if n == 1:
                name = v.decode()
            elif n == 2:
                f = {k: x for k, _, x in _wire(v)}
                fields[f[3]] = (f[1].decode(), f[5], f.get(6, b"").decode().lstrip("."), f.get(4) == _REPEATED)
            elif n == 3:
                nested.append(v)
        full = f"{scope}.{name}" if scope else name
        self.messages[full] = fields
        for m in nested:
            self._add(full, m)

    def decode(self, name: str, payload: bytes) -> dict[str, Any]:
        out: dict[str, Any] = {}
        fields = self.messages[name]
        for n, wire, v in _wire(bytes(payload)):
            if n not in fields:
                continue
            fname, ftype, tname, repeated = fields[n]
            if ftype in (_DOUBLE, _FLOAT) and wire == 2:  # packed
                fmt = "d" if ftype == _DOUBLE else "f"
                values = list(struct.unpack(f"<{len(v) // struct.calcsize(fmt)}{fmt}", v))
                out.setdefault(fname, []).extend(values)
                continue
            if ftype == _MESSAGE:
                value = self.decode(tname, v)
            elif ftype == _STRING:
                value = v.decode()
            elif ftype == _BYTES:
                value = bytes(v)
            elif ftype == _DOUBLE:
                value = struct.unpack("<d", v)[0]
            elif ftype == _FLOAT:
                value = struct.unpack("<f", v)[0]
            elif ftype == _BOOL:
                value = bool(v)
            elif ftype in _FIXED:
                value = struct.unpack(_FIXED[ftype], v)[0]
            else:  # integers and enums (varints)
                value = v
            if repeated:
                out.setdefault(fname, []).append(value)
            else:
                out[fname] = value
        return out


def decode(message) -> dict[str, Any]:
    """A foxglove.messages object -> dict, through its own schema (as a viewer decodes it)."""
    schema = message.get_schema()
    return Proto(schema.data).decode(schema.name, message.encode())
