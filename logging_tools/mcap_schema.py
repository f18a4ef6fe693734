"""Episode logs as MCAP: one protobuf channel per series, chunked, zstd-compressed, indexed.

What the writer (:mod:`logging_tools.mcap_writer`) and the reader
(:mod:`logging_tools.mcap_reader`) agree on: the schema, the names of the metadata records and
the byte layout of a message.

Encoding
--------
Every series is one channel (topic ``/obs/x``, ``/action``, ``/info/truth``, ...) with message
encoding ``protobuf`` and one shared schema, ``delay_id.Series``::

    syntax = "proto3";
    package delay_id;
    message Series {
      double t = 1;              // simulation time, seconds
      fixed64 step = 2;          // number of step() calls so far (1 for the first step)
      repeated double values = 3; // the series' values at this step, flattened (C order)
    }

Protobuf was chosen because both consumers decode it into values: Foxglove plots
``/info/truth.values[0]``, and ``rerun mcap convert`` turns each message into a struct column
``delay_id.Series:message`` with fields ``t``, ``step`` and ``values`` (a JSON channel would come
out of the converter as raw bytes). A message's log time is its simulation time in nanoseconds,
its ``sequence`` the step index.

Every field has a fixed width (``fixed64``, not a varint, for ``step``), so all messages of a
channel have the same length: the writer encodes a block of steps with numpy in one go and the
reader decodes a channel's messages the same way. Each chunk is one zstd frame with a content
checksum, which every zstd decoder verifies; the chunk's own CRC field is 0 (MCAP's "not
computed"). Per episode: a ``delay_id.episode`` metadata record (every value JSON-encoded), the
scenario file as an attachment, and at the end a ``delay_id.episode_end`` metadata record; a
summary with schemas, channels, statistics and chunk, attachment and metadata indexes.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from typing import Any

from google.protobuf import descriptor_pb2

MCAP_MAGIC = b"\x89MCAP0\r\n"
SCHEMA_NAME = "delay_id.Series"
EPISODE_METADATA = "delay_id.episode"
EPISODE_END_METADATA = "delay_id.episode_end"
LIBRARY = "delay-id logging_tools"

# Protobuf field keys: (field number << 3) | wire type; 1 = 64-bit, 2 = length-delimited.
KEY_T = (1 << 3) | 1
KEY_STEP = (2 << 3) | 1
KEY_VALUES = (3 << 3) | 2
#: Bytes of the fields ``t`` and ``step`` with their keys: every payload starts with them.
SERIES_FIXED_LENGTH = 1 + 8 + 1 + 8
#: Bytes of a message record's fields before its payload: channel id, sequence, log and publish
#: time.
MESSAGE_FIXED_LENGTH = 2 + 4 + 8 + 8
#: Every MCAP record starts with its opcode and the length of the rest.
RECORD_HEADER = struct.Struct("<BQ")


def series_file_descriptor_set() -> bytes:
    """The ``delay_id.Series`` schema as a serialised ``FileDescriptorSet`` (MCAP schema data)."""
    descriptor_set = descriptor_pb2.FileDescriptorSet()
    file = descriptor_set.file.add()
    file.name = "delay_id/series.proto"
    file.package = "delay_id"
    file.syntax = "proto3"
    message = file.message_type.add()
    message.name = "Series"
    field_type = descriptor_pb2.FieldDescriptorProto
    for number, (name, kind, label) in enumerate(
        (
            ("t", field_type.TYPE_DOUBLE, field_type.LABEL_OPTIONAL),
            ("step", field_type.TYPE_FIXED64, field_type.LABEL_OPTIONAL),
            ("values", field_type.TYPE_DOUBLE, field_type.LABEL_REPEATED),
        ),
        start=1,
    ):
        field = message.field.add()
        field.name, field.number, field.type, field.label = name, number, kind, label
    return descriptor_set.SerializeToString()


def varint(value: int) -> bytes:
    """``value`` as a protobuf varint (7 bits a byte, lowest first)."""
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def metadata_values(values: Mapping[str, Any]) -> dict[str, str]:
    """The key/value strings of a metadata record: every value JSON-encoded."""
    return {str(key): json.dumps(value, sort_keys=True) for key, value in values.items()}


def meta_from_metadata_records(records: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
    """Episode metadata from the ``delay_id.episode`` and ``delay_id.episode_end`` records.

    Parameters
    ----------
    records : mapping of record name to its key/value strings (values JSON-encoded)
    """

    def decode(values: Mapping[str, str]) -> dict[str, Any]:
        decoded = {}
        for key, text in values.items():
            try:
                decoded[key] = json.loads(text)
            except ValueError:
                decoded[key] = text
        return decoded

    meta = decode(records.get(EPISODE_METADATA, {}))
    if EPISODE_END_METADATA in records:
        meta["end"] = decode(records[EPISODE_END_METADATA])
    return meta
