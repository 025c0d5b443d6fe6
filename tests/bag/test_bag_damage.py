"""Damaged bags: flipped bytes in chunks, indexes and the summary (issue 18).

The reference is the undamaged bag, read by the independent ``mcap`` + ``mcap_ros2`` readers:
the messages of the undamaged chunks come back bit-identical, those of a damaged chunk are
skipped with a warning naming its span of log time, and ``recover`` rebuilds the bag around it.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
from bagtools import T0, mcap_file
from mcap.reader import make_reader

from wind_node.io.bag import BagWriter, read_bag, recover

TOPICS = ('/probe/static_pressure', '/air/total_temperature')


def _write(bag: Path, compression: str) -> None:
    """3 s of two topics at 100 Hz in 0.5-s chunks (6 chunks); values = sample number."""
    stamps = T0 + np.arange(300) * 10_000_000
    with BagWriter(bag, compression=compression, chunk_seconds=0.5) as writer:
        writer.write_columns(TOPICS[0], {'stamp_ns': stamps, 'fluid_pressure': np.arange(300.0)})
        writer.write_columns(TOPICS[1], {'stamp_ns': stamps + 1, 'temperature': -np.arange(300.0)})


def _reference(path: Path) -> tuple[dict[str, dict[int, float]], list]:
    """{topic: {log time: value}} decoded by mcap + mcap_ros2, and the chunk layout."""
    from mcap_ros2.decoder import DecoderFactory

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out: dict = {t: {} for t in TOPICS}
        for _, channel, message, ros in reader.iter_decoded_messages():
            value = ros.fluid_pressure if 'pressure' in channel.topic else ros.temperature
            out[channel.topic][message.log_time] = value
        chunks = sorted(reader.get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    return out, chunks


def _damaged_copy(tmp_path: Path, ref: Path, name: str, offsets: list[int]) -> Path:
    bag = tmp_path / name
    shutil.copytree(ref, bag)
    path = mcap_file(bag)
    data = bytearray(path.read_bytes())
    for off in offsets:
        data[off] ^= 0xA5
    path.write_bytes(bytes(data))
    return bag


def _check_identical(back: dict, ref: dict, lost: list[tuple[int, int]]) -> None:
    """Every message outside the lost spans is there with the same values as the undamaged
    bag's (decoded by mcap_ros2), and none inside them."""
    for topic, column in zip(TOPICS, ('fluid_pressure', 'temperature')):
        times = np.array(sorted(ref[topic]), np.int64)
        inside = np.zeros(len(times), bool)
        for a, b in lost:
            inside |= (times >= a) & (times <= b)
        np.testing.assert_array_equal(back[topic]['log_time_ns'], times[~inside])
        want = np.array([ref[topic][int(t)] for t in times[~inside]], np.float64)
        assert back[topic][column].astype(np.float64).tobytes() == want.tobytes()


@pytest.mark.parametrize('compression', ['zstd', 'none'])
def test_flipped_bytes_in_two_chunks(tmp_path, compression, caplog):
    ref_bag = tmp_path / 'ref'
    _write(ref_bag, compression)
    ref, chunks = _reference(mcap_file(ref_bag))
    assert len(chunks) == 6
    hit = [chunks[1], chunks[4]]
    offsets = [c.chunk_start_offset + c.chunk_length * 2 // 3 for c in hit]
    bag = _damaged_copy(tmp_path, ref_bag, 'bad', offsets + [o + 5 for o in offsets])
    lost = [(c.message_start_time, c.message_end_time) for c in hit]

    with caplog.at_level(logging.WARNING, logger='wind_node.io.bag'):
        back = read_bag(bag)
    _check_identical(back, ref, lost)
    warnings = [r.getMessage() for r in caplog.records if 'damaged chunk' in r.getMessage()]
    assert len(warnings) == 2, warnings
    for (a, b), text in zip(lost, warnings):  # the span each damaged chunk held
        assert f'{a} to {b} ns' in text and f'{(b - a) / 1e9:.3f} s' in text

    report = recover(bag)
    assert not report.already_complete and report.corrupt_chunks == 2
    assert [(a, b) for a, b, _ in report.damaged] == lost
    assert 'DAMAGED' in report.line()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger='wind_node.io.bag'):
        again = read_bag(bag)
    assert not caplog.records  # the rebuilt bag is clean
    _check_identical(again, ref, lost)
    with open(mcap_file(bag), 'rb') as f:  # and whole for the independent reader too
        assert sum(1 for _ in make_reader(f).iter_messages()) == 400
    assert recover(bag).already_complete


def test_damaged_index_summary_and_record_header(tmp_path, caplog):
    """Damage outside the chunk data loses nothing: a message index or the summary is rebuilt
    from the chunks' CRC-checked content; a damaged record header is jumped over."""
    ref_bag = tmp_path / 'ref'
    _write(ref_bag, 'zstd')
    ref, chunks = _reference(mcap_file(ref_bag))
    c = chunks[2]
    index_at = min(c.message_index_offsets.values())
    size = mcap_file(ref_bag).stat().st_size
    for name, where in (
        ('index', [index_at + 20]),
        ('summary', [size - 200]),
        ('both', [index_at + 20, size - 200]),
    ):
        bag = _damaged_copy(tmp_path, ref_bag, name, where)
        _check_identical(read_bag(bag), ref, [])
        report = recover(bag)
        assert not report.already_complete and report.corrupt_chunks == 0, name
        _check_identical(read_bag(bag), ref, [])
    # Damaged record headers in a file without summary (a cut file): a chunk's length field is
    # repaired from its header's sizes (nothing lost); a chunk whose opcode is damaged is
    # jumped over to the next chunk, and the span it held is reported.
    cut = chunks[-1].chunk_start_offset + chunks[-1].chunk_length
    for name, flip, loses in (('length', 5, False), ('opcode', 0, True)):
        data = bytearray(mcap_file(ref_bag).read_bytes()[:cut])
        data[c.chunk_start_offset + flip] ^= 0x40
        bag = tmp_path / name
        bag.mkdir()
        (bag / mcap_file(ref_bag).name).write_bytes(bytes(data))
        report = recover(bag)
        back = read_bag(bag)
        if not loses:
            _check_identical(back, ref, [])
            assert report.skipped_bytes == 0 and not report.damaged
            continue
        assert report.skipped_bytes > 0
        ((a, b, why),) = report.damaged
        assert why == 'unreadable record header' and a == chunks[1].message_end_time
        assert b == chunks[3].message_start_time  # the next chunk found again
        _check_identical(back, ref, [(c.message_start_time, c.message_end_time)])
