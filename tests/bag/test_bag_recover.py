"""Recovery of bags whose writer died, and the errors of damaged or missing bags."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from bagtools import T0, mcap_file, rosbags_messages
from mcap.reader import make_reader

from wind_node.commands.info import add_arguments as add_info_arguments
from wind_node.commands.info import main as main_info
from wind_node.commands.recover import add_arguments as add_recover_arguments
from wind_node.commands.recover import main as main_recover
from wind_node.io.bag import BagError, BagWriter, read_bag, recover

CHILD = r'''
import sys, time
import numpy as np
from msgs_adapters import cdr
from wind_node.io.bag import BagWriter

T0 = 1_700_000_000_000_000_000
writer = BagWriter(sys.argv[1], chunk_seconds=1.0)
writer.add_topic('/probe/static_pressure')
writer.add_topic('/ins/imu')
print('ready', flush=True)
start, i = time.monotonic(), 0
while True:
    stamp = T0 + i * 10_000_000
    fp = cdr.encode('sensor_msgs/msg/FluidPressure', {'stamp_ns': [stamp],
                    'fluid_pressure': [float(i)]}, 'probe')
    imu = cdr.encode('sensor_msgs/msg/Imu', {'stamp_ns': [stamp], 'orientation.w': [float(i)]},
                     'base_link')
    writer.write_raw('/probe/static_pressure', stamp, cdr.as_u8(fp.buffer).tobytes())
    writer.write_raw('/ins/imu', stamp, cdr.as_u8(imu.buffer).tobytes())
    print(i, flush=True)
    i += 1
    time.sleep(max(0.0, start + i * 0.01 - time.monotonic()))
'''


def test_sigkilled_recorder_loses_at_most_the_last_second(tmp_path):
    bag = tmp_path / 'killed'
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    child = subprocess.Popen(
        [sys.executable, '-c', CHILD, str(bag)], stdout=subprocess.PIPE, text=True, env=env
    )
    assert child.stdout.readline().strip() == 'ready'
    seen: list[tuple[float, int]] = []

    def collect() -> None:
        for line in child.stdout:
            seen.append((time.monotonic(), int(line)))

    reader = threading.Thread(target=collect, daemon=True)
    reader.start()
    time.sleep(2.3)
    killed_at = time.monotonic()
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=10)
    reader.join(timeout=10)
    assert child.returncode == -signal.SIGKILL

    with pytest.raises(BagError, match='recover'):
        read_bag(bag)
    report = recover(bag)
    assert not report.already_complete
    back = read_bag(bag)
    # Everything written more than 1 s (chunk_seconds) before the kill is there, plus slack
    # for a loaded machine; nothing else appears and nothing is reordered.
    must_have = max((i for t, i in seen if t < killed_at - 1.0 - 0.3), default=-1) + 1
    assert must_have >= 50, seen[-1:]
    for topic, column in (('/probe/static_pressure', 'fluid_pressure'), ('/ins/imu', 'orientation.w')):
        got = back[topic][column]
        assert len(got) >= must_have, (topic, len(got), must_have)
        np.testing.assert_array_equal(got, np.arange(len(got)))
        np.testing.assert_array_equal(back[topic]['stamp_ns'], T0 + np.arange(len(got)) * 10**7)
    # The recovered bag is a normal bag for rosbags as well.
    assert len(rosbags_messages(bag)['/ins/imu']) == len(back['/ins/imu']['stamp_ns'])
    assert report.messages == sum(len(c['stamp_ns']) for c in back.values())


def _write_reference(bag: Path, compression: str) -> dict[str, np.ndarray]:
    """3 s of two topics at 100 Hz in 0.5 s chunks; returns the stamps written per topic."""
    stamps = T0 + np.arange(300) * 10_000_000
    with BagWriter(bag, compression=compression, chunk_seconds=0.5) as writer:
        writer.write_columns(
            '/probe/static_pressure', {'stamp_ns': stamps, 'fluid_pressure': np.arange(300.0)}
        )
        writer.write_columns(
            '/air/total_temperature', {'stamp_ns': stamps + 1, 'temperature': -np.arange(300.0)}
        )
    return {'/probe/static_pressure': stamps, '/air/total_temperature': stamps + 1}


def _chunk_layout(path: Path) -> list[tuple[int, int, int]]:
    """(record start, record end, last log time) of each chunk, from the mcap library."""
    with open(path, 'rb') as f:
        summary = make_reader(f).get_summary()
    return sorted(
        (ci.chunk_start_offset, ci.chunk_start_offset + ci.chunk_length, ci.message_end_time)
        for ci in summary.chunk_indexes
    )


@pytest.mark.parametrize('compression', ['zstd', 'none'])
@pytest.mark.parametrize('where', ['mid_chunk', 'after_chunk', 'mid_index', 'summary', 'footer'])
def test_recover_truncated_file(tmp_path, compression, where):
    ref = tmp_path / 'ref'
    written = _write_reference(ref, compression)
    source = mcap_file(ref)
    chunks = _chunk_layout(source)
    data = source.read_bytes()
    third = chunks[3]
    summary_start = int.from_bytes(data[-37 + 9 : -37 + 17], 'little')
    # (cut offset, log time of the last message certainly recovered)
    cut, complete_until = {
        'mid_chunk': (third[0] + (third[1] - third[0]) * 2 // 3, chunks[2][2]),
        'after_chunk': (third[1], third[2]),  # its message indexes are lost: rebuilt
        'mid_index': (third[1] + 20, third[2]),
        'summary': (summary_start + 100, chunks[-1][2]),
        'footer': (len(data) - 4, chunks[-1][2]),
    }[where]
    bag = tmp_path / 'cut'
    bag.mkdir()
    (bag / source.name).write_bytes(data[:cut])
    with pytest.raises(BagError, match=r'truncated .*windcomp recover'):
        read_bag(bag)
    report = recover(bag)
    back = read_bag(bag)
    for topic, stamps in written.items():
        got = back[topic]['stamp_ns']
        # A prefix of what was written: nothing invented, nothing reordered.
        np.testing.assert_array_equal(got, stamps[: len(got)])
    last = max(int(back[t]['stamp_ns'][-1]) for t in back)
    if where == 'mid_chunk' and compression == 'none':
        # The complete records of the cut, uncompressed chunk are salvaged too.
        assert report.salvaged_messages > 0
        assert complete_until < last < third[2]
    else:
        assert last == complete_until, (where, last - complete_until)
    if where in ('after_chunk', 'mid_index'):
        assert report.indexes_rebuilt == 1
    assert (bag / (source.name + '.orig')).read_bytes() == data[:cut]
    # Recovering again finds nothing to do.
    assert recover(bag).already_complete


def test_recover_complete_bag_only_restores_metadata(tmp_path):
    bag = tmp_path / 'ok'
    _write_reference(bag, 'zstd')
    before = mcap_file(bag).read_bytes()
    (bag / 'metadata.yaml').unlink()
    report = recover(bag)
    assert report.already_complete and report.messages == 600
    assert mcap_file(bag).read_bytes() == before
    assert (bag / 'metadata.yaml').exists()
    assert len(rosbags_messages(bag)['/probe/static_pressure']) == 300


def test_main_recover_cli(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    add_recover_arguments(parser)
    assert main_recover(parser.parse_args([str(tmp_path / 'missing')])) == 2
    err = capsys.readouterr()
    assert 'no such file' in err.err and not err.out and len(err.err.splitlines()) == 1
    bag = tmp_path / 'b'
    _write_reference(bag, 'zstd')
    path = mcap_file(bag)
    path.write_bytes(path.read_bytes()[:-100])
    assert main_recover(parser.parse_args([str(bag), '--no-backup'])) == 0
    assert 'recovered 600 messages' in capsys.readouterr().out
    assert not list(bag.glob('*.orig'))
    info_parser = argparse.ArgumentParser()
    add_info_arguments(info_parser)
    assert main_info(info_parser.parse_args([str(bag)])) == 0
    out = capsys.readouterr().out
    assert '/air/total_temperature' in out and 'sensor_msgs/msg/Temperature' in out
    assert main_info(info_parser.parse_args([str(tmp_path / 'missing')])) == 2
    err = capsys.readouterr()
    assert 'missing: no such file' in err.err and not err.out and len(err.err.splitlines()) == 1


def test_errors_are_one_line(tmp_path):
    with pytest.raises(BagError, match='no such file'):
        read_bag(tmp_path / 'nothing')
    (tmp_path / 'empty').mkdir()
    with pytest.raises(BagError, match='not a rosbag2 bag'):
        read_bag(tmp_path / 'empty')
    (tmp_path / 'junk.mcap').write_bytes(b'hello world, not mcap')
    with pytest.raises(BagError, match='not an MCAP file'):
        read_bag(tmp_path / 'junk.mcap')
    bag = tmp_path / 'b'
    _write_reference(bag, 'zstd')
    with pytest.raises(BagError, match='exists already'):
        BagWriter(bag)
    with pytest.raises(BagError, match='no topic /nope'):
        read_bag(bag, topics=['/nope'])
    with BagWriter(tmp_path / 'c') as writer:
        with pytest.raises(BagError, match='unknown message type'):
            writer.add_topic('/x', 'nope_msgs/msg/Thing')
        with pytest.raises(BagError, match='add_topic'):
            writer.write_raw('/not_in_contract', T0, b'')
    assert issubclass(BagError, ValueError)


def test_unknown_type_without_definition(tmp_path):
    from wind_node.io.bag import records as rec
    from wind_node.io.bag.writer import McapFile

    path = tmp_path / 'strange.mcap'
    out = McapFile(path, 'none')
    out.add_schema(rec.Schema(1, 'nope_msgs/msg/Thing', 'ros2msg', b''))
    out.add_channel(rec.Channel(1, 1, '/thing', 'cdr', {}))
    record = (
        bytes([rec.OP_MESSAGE])
        + (22 + 4).to_bytes(8, 'little')
        + b'\x01\x00'
        + bytes(4)
        + T0.to_bytes(8, 'little') * 2
        + b'\x00\x01\x00\x00'
    )
    out.write_chunk(np.frombuffer(record, np.uint8), T0, T0, [(1, np.array([[T0, 0]], np.uint64))])
    out.close({})
    with pytest.raises(BagError, match="unknown message type 'nope_msgs/msg/Thing'"):
        read_bag(path)


def test_allow_truncated_reads_what_is_complete(tmp_path):
    ref = tmp_path / 'ref'
    written = _write_reference(ref, 'zstd')
    source = mcap_file(ref)
    chunks = _chunk_layout(source)
    # Cut after the 4th chunk and the first of its two message indexes.
    data = source.read_bytes()
    first_index_len = 9 + int.from_bytes(data[chunks[3][1] + 1 : chunks[3][1] + 9], 'little')
    bag = tmp_path / 'cut'
    bag.mkdir()
    (bag / source.name).write_bytes(data[: chunks[3][1] + first_index_len])
    back = read_bag(bag, allow_truncated=True)
    for topic, stamps in written.items():  # both topics of the 4th chunk, from its content
        np.testing.assert_array_equal(back[topic]['stamp_ns'], stamps[stamps <= chunks[3][2]])
