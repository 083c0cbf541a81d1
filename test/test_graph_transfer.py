"""A file in chunks (uda_ros.graph.transfer): what the trainer sends and a segmentation node on another host
puts together. No DDS: the chunks are handed over in-process, in any order, cut, corrupted or repeated."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

from uda_ros.graph.transfer import Assembler, ChunkHeader, file_sha256, local_copy, save, split


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def payload(tmp_path):
    path = tmp_path / "round_000" / "ir_gi.pt"
    path.parent.mkdir()
    path.write_bytes(np.random.default_rng(0).integers(0, 256, 10_000, dtype=np.uint8).tobytes())
    return path


def test_chunks_in_any_order_with_repeats_give_the_file_back(payload):
    chunks = list(split(payload, 1024))
    assert len(chunks) == 10 and [len(d) for _, d in chunks] == [1024] * 9 + [784]
    assert {h.sha256 for h, _ in chunks} == {file_sha256(payload)} and chunks[3][0].path == str(payload)
    shuffled = chunks + chunks[2:5]  # a few twice, as a restarted sender's latched history would repeat them
    random.Random(1).shuffle(shuffled)
    clock = Clock()
    assembler = Assembler(2**20, 30.0, clock=clock)
    results = []
    for header, data in shuffled:
        clock.now += 0.5
        results.append(assembler.add(header, data))
    done = [r for r in results if r is not None]
    assert len(done) == 1 and bytes(done[0].data) == payload.read_bytes()
    assert done[0].header.index == 0 and done[0].seconds > 0
    assert assembler.progress() is None


def test_a_missing_chunk_never_completes_and_a_cut_transfer_expires(payload):
    clock, lines = Clock(), []
    assembler = Assembler(2**20, 30.0, log=lines.append, clock=clock)
    chunks = list(split(payload, 1024))
    assert all(assembler.add(h, d) is None for h, d in chunks[:5])  # the link goes down halfway
    header, have = assembler.progress()
    assert (header.sha256, have) == (chunks[0][0].sha256, 5)
    clock.now += 29.0
    assert assembler.expire() is None
    clock.now += 2.0
    text = assembler.expire()
    assert text is not None and "incomplete: 5 of 10 chunks" in text and str(payload) in text
    assert assembler.progress() is None and assembler.expire() is None
    # The sender's latched chunks come again once the link is back: all of them, and the file is complete.
    assert [r for h, d in chunks if (r := assembler.add(h, d)) is not None][0].data == payload.read_bytes()


def test_a_corrupt_transfer_is_refused_whole(payload):
    chunks = list(split(payload, 1024))
    bad = bytearray(chunks[4][1])
    bad[7] ^= 0xFF
    chunks[4] = (chunks[4][0], bad)
    assembler = Assembler(2**20, 30.0)
    for header, data in chunks[:-1]:
        assert assembler.add(header, data) is None
    with pytest.raises(ValueError, match=r"is corrupt: its bytes hash to [0-9a-f]{12}; ignored$"):
        assembler.add(*chunks[-1])
    assert assembler.progress() is None


def test_a_newer_file_replaces_the_transfer_in_progress(payload, tmp_path):
    newer = tmp_path / "round_001.pt"
    newer.write_bytes(b"new weights" * 300)
    lines = []
    assembler = Assembler(2**20, 30.0, log=lines.append)
    old, new = list(split(payload, 1024)), list(split(newer, 1024))
    for header, data in old[:3]:
        assembler.add(header, data)
    results = [assembler.add(h, d) for h, d in new]
    assert results[-1] is not None and bytes(results[-1].data) == newer.read_bytes()
    assert len(lines) == 1 and "abandoned at 3 of 10 chunks" in lines[0] and str(newer) in lines[0]
    # Chunks of a file already received (the latched history after a restart of the sender) are skipped.
    assert all(assembler.add(h, d) is None for h, d in new) and assembler.progress() is None


def test_oversized_wrong_length_and_ignored_chunks(payload):
    chunks = list(split(payload, 1024))
    with pytest.raises(ValueError, match=r"over the cap of 0 MiB; ignored$"):
        Assembler(5000, 30.0).add(*chunks[0])
    assembler = Assembler(2**20, 30.0)
    with pytest.raises(ValueError, match=r"holds 1000 bytes, expected 1024; skipped$"):
        assembler.add(chunks[0][0], chunks[0][1][:1000])
    assembler.add(*chunks[0])
    assembler.ignore(chunks[0][0].sha256)  # e.g. the same file was found on this host
    assert assembler.progress() is None
    assert all(assembler.add(h, d) is None for h, d in chunks) and assembler.progress() is None


def test_an_empty_file_is_one_empty_chunk(tmp_path):
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    [(header, data)] = split(empty, 1024)
    assert (header.chunks, header.length, len(data)) == (1, 0, 0)
    assert bytes(Assembler(2**20, 30.0).add(header, data).data) == b""


@pytest.mark.parametrize("change, message", [
    ({"sha256": "ABC"}, "is not 64 lowercase hex digits"),
    ({"index": 10}, "out of range"),
    ({"index": -1}, "out of range"),
    ({"chunk_size": 0}, "out of range"),
    ({"size": True}, "size is true, expected int"),
    ({"path": None, "drop": "path"}, "no 'path'"),
])
def test_bad_headers_are_one_line_errors(payload, change, message):
    header = json.loads(next(split(payload, 1024))[0].to_json())
    header.update({k: v for k, v in change.items() if k != "drop"})
    header.pop(change.get("drop", ""), None)
    with pytest.raises(ValueError, match=message):
        ChunkHeader.from_json(json.dumps(header))
    with pytest.raises(ValueError, match="not JSON"):
        ChunkHeader.from_json("{trunc")


def test_save_writes_the_bytes_under_the_final_name_only(payload, tmp_path):
    out = tmp_path / "models" / "a.pt"
    assert save(payload.read_bytes(), out) == out and out.read_bytes() == payload.read_bytes()
    assert [p.name for p in out.parent.iterdir()] == ["a.pt"]  # no temporary left beside it


def test_a_local_copy_is_the_first_candidate_of_the_transfer_s_size(payload, tmp_path):
    header = next(split(payload, 1024))[0]
    short = tmp_path / "short.pt"
    short.write_bytes(b"x")
    copy = tmp_path / "copy.pt"
    copy.write_bytes(payload.read_bytes())
    assert local_copy(header, tmp_path / "none.pt", short, copy, payload) == copy
    assert local_copy(header, tmp_path / "none.pt", short) is None


def test_chunk_messages_round_trip_through_cdr(payload):
    from uda_ros.errors import InputError
    from uda_ros.io import image_codec as codec
    from uda_ros.nodes.messages import CHUNK, chunk_message, decode_chunk, encode

    chunks = list(split(payload, 4096))
    decoded = [decode_chunk(chunk_message(h, d), "/uda/model/update/chunks") for h, d in chunks]
    assert [(h, bytes(d)) for h, d in decoded] == [(h, bytes(d)) for h, d in chunks]
    assembler = Assembler(2**20, 30.0)
    assert [r for h, d in decoded if (r := assembler.add(h, d))][0].data == payload.read_bytes()
    with pytest.raises(InputError, match=r"^/uda/model/update/chunks: not a valid"):
        decode_chunk(b"\x00\x01", "/uda/model/update/chunks")
    bad = encode(codec.typestore().types[CHUNK](
        layout=codec.typestore().types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
        data=np.zeros(3, np.uint8)))
    with pytest.raises(InputError, match="one layout dimension holding its header, got 0"):
        decode_chunk(bad, "/uda/model/update/chunks")
