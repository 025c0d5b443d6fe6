"""The CRC-32 of MCAP's records (ISA-L's, for speed) against its definition: the standard check
value of CRC-32/ISO-HDLC and zlib's crc32 (the implementation MCAP's own readers use)."""

from __future__ import annotations

import zlib

import numpy as np

from wind_node.io.bag import records


def test_the_standard_check_value() -> None:
    assert records.crc32(b"123456789") == 0xCBF43926
    assert records.crc32(b"") == 0


def test_equal_to_zlib_on_buffers_of_every_size_and_offset() -> None:
    rng = np.random.default_rng(11)
    data = rng.integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()
    view = memoryview(data)
    for n in [1, 2, 3, 7, 15, 16, 17, 63, 64, 65, 4095, 4096, 4097, 1 << 20]:
        for start in (0, 1, 5):
            part = view[start : start + n]
            assert records.crc32(part) == zlib.crc32(part), (n, start)
    assert records.crc32(bytearray(data[:1000])) == zlib.crc32(data[:1000])
