#!/usr/bin/env python3
"""Fuzz the serial parsers: random bytes and mutated frames between valid frames.

For every parser (aimms, nmea, vectornav, pscan, novatel) a byte stream is built from a
pool of valid frames (random field values, each carrying a tag that identifies
it), of which a share is left intact, a share is mutated (bit flips,
truncation, insertion, duplication of a slice) and garbage is put between
them (random bytes, bytes rich in sync characters, long random blobs). The
stream is fed in random chunk sizes (1 byte .. 1 KiB). Checks:

- no exception escapes ``feed`` and the safety net never fires (``internal_errors`` == 0);
- every intact valid frame is recovered, in order, with all its fields (the
  record equals that of the frame decoded alone, whose tag is checked first).
  A frame lost because a *mutated* frame passed its checksum by chance and its
  (wrong) length swallowed the next frame is reported as ``missed_explained``
  (possible only with the AIMMS binary framing, whose 16-bit byte sum cannot
  see e.g. the same bit flipped in ID and ~ID; line framing resyncs on every
  ``$``, so there any loss fails); any other loss is ``missed_unexplained``
  and fails the run. ``spurious`` = records decoded from mutated frames that
  passed the checksum (a property of the checksums, reported); of them,
  "with intact content" decode to the unmutated frame's values (e.g. a hex
  checksum digit flipped between upper and lower case).

Out-of-range frames (``fuzz_out_of_range``): frames whose checksum holds but whose one field
carries a value outside its physical range (``wind_node.physics.limits``: 1e30, -1e30, 1e300,
+-inf, just beyond either bound; for every range-checked field of every sentence and packet, and
for the time fields: GPS week, sample time). "Passed as valid" = a record came out with that
value (the field not NaN; for a sample time: the parser's sample clock gave it a stamp). Aim: 0.

Prints frames/s (frames = intact + mutated frames fed, parse time only) and
the counts. Usage: ``python3 tools/fuzz_parsers.py --frames 1000000``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import struct  # noqa: E402

from wind_node.io.parsers import aimms, nmea, novatel, probe_scan, vectornav  # noqa: E402
from wind_node.io.parsers.framing import nmea_wrap  # noqa: E402
from wind_node.physics.limits import LIMITS  # noqa: E402

KINDS = ("aimms", "nmea", "vectornav", "pscan", "novatel")
POOL = 4096  # tags unique within the pool; alignment window far smaller
WINDOW = 64
_D = math.pi / 180.0


# -- pools of valid frames: (bytes, key or None for non-data frames) --------------------------
def _pool_aimms(rng: random.Random) -> list:
    pool = []
    for tag in range(POOL):
        if rng.random() < 0.6:
            praw = rng.randrange(20000, 52000)
            f = aimms.encode_met(
                utc_s=tag,
                temperature=rng.uniform(220, 310),
                rh=rng.uniform(0, 1),
                p_static=2.0 * praw,
                wind_n=rng.uniform(-60, 60),
                wind_e=rng.uniform(-60, 60),
                status=rng.randrange(8),
            )
            pool.append((f, ("M", tag, praw)))
        else:
            alt = rng.randrange(-300, 15000)
            f = aimms.encode_state(
                tag,
                lat=rng.uniform(-90, 90),
                lon=rng.uniform(-180, 180),
                alt=alt,
                v_n=rng.uniform(-200, 200),
                v_e=rng.uniform(-200, 200),
                v_d=rng.uniform(-20, 20),
                roll=rng.uniform(-1, 1),
                pitch=rng.uniform(-0.5, 0.5),
                heading=rng.uniform(0, 6.28),
                tas=rng.uniform(30, 250),
                w_wind=rng.uniform(-10, 10),
                sideslip=rng.uniform(-0.2, 0.2),
                aoa_ratio=rng.uniform(-1, 1),
                sideslip_ratio=rng.uniform(-1, 1),
            )
            pool.append((f, ("S", tag, alt)))
    return pool


def _q(x: float, whole=round) -> int | str:
    """``whole(x)`` for a key, or the value's repr when it is not finite: a corrupted frame
    that passes its checksum can carry a field the parser set to NaN (out of range, counted)."""
    return whole(x) if math.isfinite(x) else repr(x)


def _key_aimms(r):
    if isinstance(r, aimms.AimmsMet):
        return ("M", _q(r.t_sample, int), _q(r.p_static / 2.0))
    if isinstance(r, aimms.AimmsState):
        return ("S", _q(r.t_sample, int), _q(r.alt))
    return None


def _pool_nmea(rng: random.Random) -> list:
    pool = []
    for tag in range(POOL):
        k = rng.randrange(5)
        t = 3600.0 + tag * 0.01
        if k == 0:
            f = nmea.encode_gga(
                t,
                rng.uniform(-89, 89),
                rng.uniform(-179, 179),
                rng.uniform(-100, 12000),
                rng.uniform(-100, 80),
                quality=rng.choice((1, 2, 4, 5)),
                n_sat=rng.randrange(4, 30),
                hdop=rng.uniform(0.5, 5),
                talker=rng.choice(("GP", "GN", "IN")),
            )
            pool.append((f, ("GGA", tag)))
        elif k == 1:
            f = nmea.encode_vtg(tag * 0.01 * _D, rng.uniform(0, 250), rng.uniform(0, 6.2))
            pool.append((f, ("VTG", tag)))
        elif k == 2:
            pool.append((nmea.encode_hdt(tag * 0.01 * _D, talker="GN"), ("HDT", tag)))
        elif k == 3:
            f = nmea.encode_gst(
                t,
                *(rng.uniform(0, 5) for _ in range(3)),
                rng.uniform(0, 3),
                *(rng.uniform(0, 5) for _ in range(3)),
            )
            pool.append((f, ("GST", tag)))
        else:
            f = nmea.encode_pashr(
                t,
                rng.uniform(0, 6.28),
                rng.uniform(-1, 1),
                rng.uniform(-0.5, 0.5),
                rng.uniform(-1, 1),
                rng.uniform(0, 0.01),
                rng.uniform(0, 0.01),
                rng.uniform(0, 0.01),
            )
            pool.append((f, ("PASHR", tag)))
    return pool


def _key_nmea(r):
    if isinstance(r, (nmea.NmeaVTG,)):
        return ("VTG", _q(math.degrees(r.course) * 100))
    if isinstance(r, nmea.NmeaHDT):
        return ("HDT", _q(math.degrees(r.heading) * 100))
    name = type(r).__name__[4:].upper()
    return (name, _q((r.t_sample - 3600.0) * 100))


def _pool_vn(rng: random.Random) -> list:
    pool = []
    for tag in range(POOL):
        k = rng.random()
        crc = rng.random() < 0.5
        if k < 0.45:
            f = vectornav.encode_vnins(
                1000.0 + tag * 0.005,
                2300,
                rng.randrange(1 << 16),
                rng.uniform(-3.1, 3.1),
                rng.uniform(-1, 1),
                rng.uniform(-1.5, 1.5),
                rng.uniform(-89, 89),
                rng.uniform(-179, 179),
                rng.uniform(-100, 12000),
                rng.uniform(-200, 200),
                rng.uniform(-200, 200),
                rng.uniform(-20, 20),
                0.01,
                2.5,
                0.1,
                crc16=crc,
            )
            pool.append((f, ("INS", tag)))
        elif k < 0.95:
            f = vectornav.encode_vnymr(
                (-180 + tag * 0.05) * _D,
                rng.uniform(-1, 1),
                rng.uniform(-1, 1),
                *(rng.uniform(-6e-5, 6e-5) for _ in range(3)),
                *(rng.uniform(-30, 30) for _ in range(3)),
                *(rng.uniform(-3, 3) for _ in range(3)),
                crc16=crc,
            )
            pool.append((f, ("YMR", tag)))
        else:
            from wind_node.io.parsers.framing import nmea_wrap

            pool.append((nmea_wrap(f"VNRRG,{rng.randrange(100):02d},{rng.randrange(1000)}", crc16=crc), None))
    return pool


def _key_vn(r):
    if isinstance(r, vectornav.VnINS):
        return ("INS", _q((r.t_sample - 1000.0) / 0.005))
    if isinstance(r, vectornav.VnYMR):
        return ("YMR", _q((math.degrees(r.yaw) + 180) / 0.05))
    return None


def _pool_pscan(rng: random.Random) -> list:
    return [
        (
            probe_scan.encode_pscan(
                tag,
                tag * 0.01,
                rng.uniform(15000, 105000),
                rng.uniform(0, 20000),
                rng.uniform(-2000, 2000),
                rng.uniform(-2000, 2000),
                rng.uniform(220, 320),
                rng.uniform(0, 1),
            ),
            ("P", tag),
        )
        for tag in range(POOL)
    ]


def _key_pscan(r):
    return ("P", r.seq) if isinstance(r, probe_scan.PScan) else None


def _pool_novatel(rng: random.Random) -> list:
    pool = []
    for tag in range(POOL):
        if rng.random() < 0.8:
            f = novatel.encode_inspvasa(
                2300,
                1000.0 + tag * 0.005,
                rng.uniform(-89, 89),
                rng.uniform(-179, 179),
                rng.uniform(-100, 12000),
                rng.uniform(-200, 200),
                rng.uniform(-200, 200),
                rng.uniform(-20, 20),
                rng.uniform(-1, 1),
                rng.uniform(-0.5, 0.5),
                rng.uniform(0, 6.28),
            )
        else:
            body = (
                f"RAWIMUSA,2300,{1000.0 + tag * 0.005:.3f};2300,{1000.0 + tag * 0.005:.6f},{rng.randrange(1 << 32):08x},"
                + ",".join(str(rng.randint(-(1 << 31), (1 << 31) - 1)) for _ in range(6))
            ).encode()
            f = b"%" + body + b"*%08x\r\n" % novatel.novatel_crc32(body)
        pool.append((f, ("N", tag)))
    return pool


def _key_novatel(r):
    return ("N", _q((r.t_sample - 1000.0) / 0.005))


SPEC = {
    "aimms": (aimms.AimmsParser, _pool_aimms, _key_aimms, b"\x01\xfe\xff\x00\x12\x23"),
    "nmea": (nmea.NmeaParser, _pool_nmea, _key_nmea, b"$*\r\n,GPGGA0123456789ABCDEF"),
    "vectornav": (vectornav.VectorNavParser, _pool_vn, _key_vn, b"$*\r\n,VNINSYMR0123456789ABCDEF"),
    "pscan": (probe_scan.ProbeScanParser, _pool_pscan, _key_pscan, b"$*\r\n,PSCAN0123456789"),
    "novatel": (novatel.NovatelParser, _pool_novatel, _key_novatel, b"#%*;\r\n,INSPVASA0123456789abcdef"),
}


def _full_keys(cls, keyf, pool: list) -> list:
    """Replace each tag key by the whole decoded record (minus t_rx), after checking
    that the frame alone decodes to the tag it was built with. Whole-record keys
    keep a corrupted frame that passed its checksum (e.g. the same bit flipped in
    two characters cancels in an XOR) from matching another frame's key."""
    out = []
    for f, key in pool:
        recs = cls().feed(f, 0.0)
        if key is None:
            out.append((f, None))
            continue
        if len(recs) != 1 or keyf(recs[0]) != key:
            raise AssertionError(f"pool frame {f!r} decodes to {recs!r}, expected tag {key}")
        out.append((f, _rkey(recs[0])))
    return out


_CONTEXT_FIELDS = ("t_rx", "gap")  # depend on the stream around the frame, not on the frame


def _rkey(r) -> str:
    return repr([v for k, v in zip(r._fields, r) if k not in _CONTEXT_FIELDS])  # repr: NaN == NaN


# -- stream construction -------------------------------------------------------------------------
def _mutate(rng: random.Random, f: bytes) -> bytes:
    n = len(f)
    m = rng.randrange(4)
    if m == 0:  # 1..3 bit flips
        b = bytearray(f)
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(n)
            b[i] ^= 1 << rng.randrange(8)
        return bytes(b)
    if m == 1:  # truncation
        return f[: rng.randrange(1, n)]
    if m == 2:  # insertion inside the frame
        i = rng.randrange(1, n)
        return f[:i] + rng.randbytes(rng.randint(1, 8)) + f[i:]
    a = rng.randrange(0, n - 1)  # duplication of a slice
    b = rng.randrange(a + 1, min(n, a + 16) + 1)
    return f[:b] + f[a:b] + f[b:]


def _garbage(rng: random.Random, rich: bytes) -> bytes:
    u = rng.random()
    if u < 0.5:
        return rng.randbytes(rng.randint(1, 48))
    if u < 0.95:  # sync-rich: fake headers, stray '$' and line ends
        return bytes(
            rng.choice(rich) if rng.random() < 0.6 else rng.randrange(256) for _ in range(rng.randint(1, 48))
        )
    return rng.randbytes(rng.randint(256, 4096))


def build_block(rng: random.Random, pool: list, start: int, count: int, rich: bytes):
    """``count`` frame slots from pool position ``start``: (stream bytes, expected keys,
    n_intact, n_mutated, garbage bytes, keys of the mutated frames)."""
    parts = []
    expected = []
    mutated = set()
    n_int = n_mut = n_garb = 0
    for j in range(count):
        f, key = pool[(start + j) % POOL]
        u = rng.random()
        if u < 0.25:
            g = _garbage(rng, rich)
            parts.append(g)
            n_garb += len(g)
        if u < 0.7:
            parts.append(f)
            n_int += 1
            if key is not None:
                expected.append(key)
        else:
            g = _mutate(rng, f)
            parts.append(g)
            if f in g:  # the mutation left a whole frame (e.g. duplicated CR LF): it must be found
                n_int += 1
                if key is not None:
                    expected.append(key)
            else:
                n_mut += 1
                if key is not None:
                    mutated.add(key)
    return b"".join(parts), expected, n_int, n_mut, n_garb, mutated


def _chunks(rng: random.Random, data: bytes):
    i = 0
    n = len(data)
    while i < n:
        u = rng.random()
        k = rng.randint(1, 8) if u < 0.2 else (rng.randint(1, 64) if u < 0.7 else rng.randint(1, 1024))
        yield data[i : i + k]
        i += k


class _Aligner:
    """Greedy in-order matching of output keys against expected keys."""

    def __init__(self) -> None:
        self.expected: list = []
        self.j = 0
        self.recovered = 0
        self.missed_explained = 0
        self.missed_unexplained = 0
        self.spurious = 0
        self.spurious_same_content = 0
        self.mutated: set = set()
        self._spurious_since_match = 0
        self._read_fa = False

    def add_expected(self, keys: list) -> None:
        self.expected.extend(keys)

    def output(self, key) -> None:
        exp = self.expected
        j = self.j
        hi = min(len(exp), j + WINDOW)
        for i in range(j, hi):
            if exp[i] == key:
                missed = i - j
                if missed:
                    if self._spurious_since_match or self._read_fa:
                        self.missed_explained += missed
                    else:
                        self.missed_unexplained += missed
                self.recovered += 1
                self.j = i + 1
                self._spurious_since_match = 0
                return
        self.spurious += 1
        if key in self.mutated:  # a mutation that kept the content (e.g. 'a' -> 'A' in a hex checksum)
            self.spurious_same_content += 1
        self._spurious_since_match += 1

    def begin_read(self, false_accept: bool) -> None:
        """``false_accept``: a corrupted frame passed the checksum in this read
        but its decoder rejected it (no record to place it)."""
        self._read_fa = false_accept

    def end_read(self) -> None:
        if self._read_fa:  # it may have swallowed the first frame of the next read
            self._spurious_since_match += 1
        self._read_fa = False

    def finish(self) -> None:
        rest = len(self.expected) - self.j
        if rest:
            if self._spurious_since_match:
                self.missed_explained += rest
            else:
                self.missed_unexplained += rest
        self.j = len(self.expected)

    def compact(self) -> None:
        if self.j > 10 * WINDOW:
            cut = self.j - WINDOW
            del self.expected[:cut]
            self.j -= cut


def fuzz_one(kind: str, frames: int, seed: int = 1, block: int = 2000) -> dict:
    """Fuzz one parser with ``frames`` frame slots; returns counts and timing."""
    cls, mkpool, keyf, rich = SPEC[kind]
    rng = random.Random(f"{seed}-{kind}")
    pool = _full_keys(cls, keyf, mkpool(rng))
    parser = cls()
    al = _Aligner()
    t_parse = 0.0
    n_int = n_mut = n_garb = n_bytes = n_feeds = 0
    pos = 0
    t_rx = 0.0
    last_rej = 0
    while pos < frames:
        cnt = min(block, frames - pos)
        data, exp, a, b, g, mut = build_block(rng, pool, pos, cnt, rich)
        al.mutated = mut
        if pos + cnt >= frames:
            data += b"\x00\r\n" * 100  # lets a framer waiting on a fake header finish
        pos += cnt
        n_int += a
        n_mut += b
        n_garb += g
        n_bytes += len(data)
        al.add_expected(exp)
        chunks = list(_chunks(rng, data))
        n_feeds += len(chunks)
        feed = parser.feed
        outs = []
        cnt_ = parser.counters
        t0 = time.perf_counter()
        for ch in chunks:
            t_rx += 0.001
            outs.append((feed(ch, t_rx), cnt_["unknown_ids"] + cnt_["length_errors"] + cnt_["parse_errors"]))
        t_parse += time.perf_counter() - t0
        for recs, n_rej in outs:
            # A frame passed its checksum but its decoder rejected it: a false accept
            # somewhere in this read (order within the read unknown).
            al.begin_read(n_rej != last_rej)
            last_rej = n_rej
            for r in recs:
                if keyf(r) is not None:
                    al.output(_rkey(r))
            al.end_read()
        al.compact()
    al.finish()
    c = dict(parser.counters)
    n_frames = n_int + n_mut
    return {
        "kind": kind,
        "frames": n_frames,
        "intact": n_int,
        "mutated": n_mut,
        "garbage_bytes": n_garb,
        "bytes": n_bytes,
        "feeds": n_feeds,
        "recovered": al.recovered,
        "expected": al.recovered + al.missed_explained + al.missed_unexplained,
        "missed_explained": al.missed_explained,
        "missed_unexplained": al.missed_unexplained,
        "spurious": al.spurious,
        "spurious_same_content": al.spurious_same_content,
        "parse_s": t_parse,
        "frames_per_s": n_frames / t_parse if t_parse > 0 else float("inf"),
        "mb_per_s": n_bytes / t_parse / 1e6 if t_parse > 0 else float("inf"),
        "counters": c,
        # Line framing restarts at every '$': nothing can swallow an intact line.
        "ok": al.missed_unexplained == 0
        and c["internal_errors"] == 0
        and (kind == "aimms" or al.missed_explained == 0),
    }


def run(frames: int = 1_000_000, seed: int = 1, kinds=KINDS, verbose: bool = False) -> list[dict]:
    """Fuzz every parser in ``kinds`` with ``frames`` frame slots in total."""
    per = max(1, frames // len(kinds))
    results = []
    for k in kinds:
        r = fuzz_one(k, per, seed)
        results.append(r)
        if verbose:
            print(_fmt(r), flush=True)
    return results


def _fmt(r: dict) -> str:
    c = r["counters"]
    return (
        f"{r['kind']:9s} frames {r['frames']:8d} (intact {r['intact']}, mutated {r['mutated']}), "
        f"garbage {r['garbage_bytes']} B, {r['feeds']} reads | recovered {r['recovered']}/{r['expected']} "
        f"missed {r['missed_unexplained']} (+{r['missed_explained']} behind a false accept), "
        f"spurious {r['spurious']} ({r['spurious_same_content']} with intact content) | "
        f"{r['frames_per_s']:,.0f} frames/s, {r['mb_per_s']:.1f} MB/s | "
        f"ok {c['frames_ok']} cs_err {c['checksum_errors']} resync {c['resync_bytes']} unknown {c['unknown_ids']} "
        f"len_err {c['length_errors']} parse_err {c['parse_errors']} too_long {c['too_long']} "
        f"non_data {c['non_data']} internal {c['internal_errors']} | {'OK' if r['ok'] else 'FAIL'}"
    )


def bench_clean(n: int = 50_000) -> list[tuple[str, str, float]]:
    """Clean-stream parse rate per sentence type: (name, read size, frames/s)."""
    R = math.radians
    cases = {
        "aimms met": (aimms.AimmsParser, aimms.encode_met(100, 280.0, 0.5, 80000, 1.0, -2.0)),
        "aimms state": (aimms.AimmsParser, aimms.encode_state(101, lat=50.0, lon=8.0, alt=1000, tas=80.0)),
        "nmea GGA": (nmea.NmeaParser, nmea.encode_gga(100.0, 50.1, 8.2, 300.0, 47.0)),
        "nmea PASHR": (nmea.NmeaParser, nmea.encode_pashr(100.0, R(90), R(1), R(-1))),
        "VNINS": (
            vectornav.VectorNavParser,
            vectornav.encode_vnins(1.0, 2000, 0x0101, 0.1, 0.2, 0.3, 50.0, 8.0, 100.0, 1, 2, 3),
        ),
        "VNYMR crc16": (
            vectornav.VectorNavParser,
            vectornav.encode_vnymr(
                0.1, 0.2, 0.3, 1e-5, 2e-5, 3e-5, 0, 0, -9.81, 0.01, 0.02, 0.03, crc16=True
            ),
        ),
        "PSCAN": (probe_scan.ProbeScanParser, probe_scan.encode_pscan(1, 0.01, 7e4, 4e3, 10, -5, 280, 0.4)),
    }
    out = []
    for name, (cls, f) in cases.items():
        data = f * n
        for label, chunks in (
            ("4 KiB reads", [data[i : i + 4096] for i in range(0, len(data), 4096)]),
            ("1 frame/read", [f] * n),
        ):
            p = cls()
            t0 = time.perf_counter()
            k = sum(len(p.feed(c, 0.0)) for c in chunks)
            dt = time.perf_counter() - t0
            if k != n:
                raise AssertionError(f"{name}: {k} of {n} frames decoded")
            out.append((name, label, n / dt))
    return out


# -- valid-checksum frames carrying out-of-range values ---------------------------------------------
_DEG = 180.0 / math.pi
_KNOT = nmea.KNOT


def _bad_values(rng: random.Random, limit: str, n: int) -> list[float]:
    """``n`` record-space values outside the range ``limit`` (both sides, far and near, +-inf)."""
    lo, hi = LIMITS[limit].lo, LIMITS[limit].hi
    span = hi - lo
    pool = [
        1e30,
        -1e30,
        1e300,
        math.inf,
        -math.inf,
        hi + 0.01 * span + 1e-6,
        lo - 0.01 * span - 1e-6,
        hi * 10 + 1,
        lo * 10 - 1,
    ]
    out = [v for v in pool if not lo <= v <= hi]
    out += [hi + span * rng.uniform(0.001, 100) for _ in range(n)] + [
        lo - span * rng.uniform(0.001, 100) for _ in range(n)
    ]
    return out


def _w(x: float) -> str:
    return "inf" if x == math.inf else "-inf" if x == -math.inf else f"{x:.9g}"


def _novatel_frame(body: str) -> bytes:
    b = body.encode()
    return b"%" + b + b"*%08x\r\n" % novatel.novatel_crc32(b)


_GGA = "GPGGA,120000.00,4500.000,N,00700.000,E,1,08,{hdop},{alt},M,{und},M,,"
_VNINS = (
    "VNINS,{tow},{week},0002,{yaw},{pitch},{roll},{lat},{lon},{alt},{v_n},{v_e},{v_d},"
    "{att_unc},{pos_unc},{vel_unc}"
)
_VNINS_OK = dict(
    tow="1000.0",
    week="2300",
    yaw="10.0",
    pitch="2.0",
    roll="-3.0",
    lat="45.0",
    lon="7.0",
    alt="1000.0",
    v_n="50.0",
    v_e="-2.0",
    v_d="0.5",
    att_unc="0.1",
    pos_unc="1.0",
    vel_unc="0.1",
)
_YMR = "VNYMR,{yaw},{pitch},{roll},{mag_x},{mag_y},{mag_z},{a_x},{a_y},{a_z},{p},{q},{r}"
_YMR_OK = dict(
    yaw="10.0",
    pitch="2.0",
    roll="-3.0",
    mag_x="0.2",
    mag_y="0.1",
    mag_z="0.4",
    a_x="0.1",
    a_y="0.0",
    a_z="-9.8",
    p="0.01",
    q="0.02",
    r="0.03",
)
_PSCAN = "PSCAN,1,{t_sample},{p_si},{q_ci},{dp_alpha},{dp_beta},{T_total},{rh}"
_PSCAN_OK = dict(
    t_sample="0.01",
    p_si="70000.0",
    q_ci="4500.0",
    dp_alpha="12.5",
    dp_beta="-3.25",
    T_total="15.0",
    rh="0.45",
)
_INSPVA = "INSPVASA,2300,1000.000;{week},{t_sample},{lat},{lon},{height},{v_n},{v_e},{v_u},{roll},{pitch},{azimuth},INS_SOLUTION_GOOD"
_INSPVA_OK = dict(
    week="2300",
    t_sample="1000.0",
    lat="45.0",
    lon="7.0",
    height="1000.0",
    v_n="50.0",
    v_e="-2.0",
    v_u="0.5",
    roll="1.0",
    pitch="2.0",
    azimuth="10.0",
)


def _templates():
    """kind -> [(record field, limit, wire(value) -> frame bytes)]; a ``limit`` of "sample_time"
    is checked by the stamping, "gps_week" by the parser's frame rejection."""
    ident = lambda x: x  # noqa: E731
    deg = lambda x: x * _DEG  # noqa: E731

    def fmt(template, ok, key, conv, wrap):
        return lambda x: wrap(template.format(**{**ok, key: _w(conv(x))}))

    def crc16(b):
        return nmea_wrap(b, crc16=True)

    t = {"nmea": [], "vectornav": [], "pscan": [], "novatel": [], "aimms": []}
    gga_ok = dict(hdop="1.0", alt="300.0", und="47.0")
    for key, field, lim in (
        ("alt", "alt_msl", "alt"),
        ("und", "undulation", "geoid_separation"),
        ("hdop", "hdop", "dop"),
    ):
        t["nmea"].append((field, lim, fmt(_GGA, gga_ok, key, ident, nmea_wrap)))
    for field, lim, body in (
        ("lat", "lat", "GPGGA,120000.00,{}00.000,N,00700.000,E,1,08,1.0,300.0,M,47.0,M,,"),
        ("lon", "lon", "GPGGA,120000.00,4500.000,N,{}00.000,E,1,08,1.0,300.0,M,47.0,M,,"),
    ):
        t["nmea"].append(
            (
                field,
                lim,
                lambda x, b=body: nmea_wrap(
                    b.format(min(int(abs(x)), 10**12) if math.isfinite(x) else 10**12)
                ),
            )
        )
    t["nmea"] += [
        ("course", "course", lambda x: nmea_wrap(f"GPVTG,{_w(deg(x))},T,,M,1.0,N,,K,A")),
        ("speed", "speed", lambda x: nmea_wrap(f"GPVTG,10.0,T,,M,{_w(x / _KNOT)},N,,K,A")),
        ("heading", "heading", lambda x: nmea_wrap(f"GPHDT,{_w(deg(x))},T")),
        ("heading_sensor", "heading", lambda x: nmea_wrap(f"HCHDG,{_w(deg(x))},0.0,E,1.0,E")),
        (
            "speed",
            "speed",
            lambda x: nmea_wrap(f"GPRMC,120000.00,A,4500.000,N,00700.000,E,{_w(x / _KNOT)},10.0,010125,,"),
        ),
        ("rms", "sigma_length", lambda x: nmea_wrap(f"GPGST,120000.00,{_w(x)},1.0,1.0,10.0,1.0,1.0,1.0")),
        (
            "roll",
            "roll",
            lambda x: nmea_wrap(f"PASHR,120000.000,10.00,T,{_w(deg(x))},1.00,0.00,0.1,0.1,0.1,1,1"),
        ),
        (
            "pitch",
            "pitch",
            lambda x: nmea_wrap(f"PASHR,120000.000,10.00,T,1.00,{_w(deg(x))},0.00,0.1,0.1,0.1,1,1"),
        ),
        ("heading", "heading", lambda x: nmea_wrap(f"PASHR,ATT,1000.0,{_w(deg(x))},1.0,1.0,0.01,0.01,0")),
    ]
    for key, lim, conv in (
        ("yaw", "heading", deg),
        ("pitch", "pitch", deg),
        ("roll", "roll", deg),
        ("lat", "lat", ident),
        ("lon", "lon", ident),
        ("alt", "alt", ident),
        ("v_n", "v_n", ident),
        ("v_e", "v_e", ident),
        ("v_d", "v_d", ident),
        ("att_unc", "sigma_angle", deg),
        ("pos_unc", "sigma_length", ident),
        ("vel_unc", "sigma_velocity", ident),
        ("tow", "sample_time", ident),
        ("week", "gps_week", ident),
    ):
        field = {"tow": "t_sample"}.get(key, key)
        wire = fmt(_VNINS, _VNINS_OK, key, conv, crc16)
        if key == "week":
            wire = lambda x: crc16(_VNINS.format(**{**_VNINS_OK, "week": str(int(max(min(x, 1e12), -1e12)))}))  # noqa: E731
        t["vectornav"].append((field, lim, wire))
    for key, lim, conv in (
        ("yaw", "heading", deg),
        ("roll", "roll", deg),
        ("mag_x", "mag", lambda x: x / vectornav.GAUSS),
        ("a_z", "accel", ident),
        ("q", "q", ident),
    ):
        t["vectornav"].append((key, lim, fmt(_YMR, _YMR_OK, key, conv, crc16)))
    for key, lim, conv in (
        ("p_si", "p_si", ident),
        ("q_ci", "q_ci", ident),
        ("dp_alpha", "dp_alpha", ident),
        ("dp_beta", "dp_beta", ident),
        ("T_total", "T_total", lambda x: x - 273.15),
        ("rh", "rh", ident),
        ("t_sample", "sample_time", ident),
    ):
        t["pscan"].append((key, lim, fmt(_PSCAN, _PSCAN_OK, key, conv, nmea_wrap)))
    for key, lim, conv in (
        ("lat", "lat", ident),
        ("lon", "lon", ident),
        ("height", "alt", ident),
        ("v_n", "v_n", ident),
        ("v_u", "v_d", ident),
        ("roll", "roll", deg),
        ("pitch", "pitch", deg),
        ("azimuth", "heading", deg),
        ("t_sample", "sample_time", ident),
    ):
        t["novatel"].append((key, lim, fmt(_INSPVA, _INSPVA_OK, key, conv, _novatel_frame)))
    t["novatel"].append(
        (
            "week",
            "gps_week",
            lambda x: _novatel_frame(
                _INSPVA.format(**{**_INSPVA_OK, "week": str(int(max(min(x, 1e12), -1e12)))})
            ),
        )
    )
    # AIMMS-20: raw integers/floats packed as the packet holds them (beyond the encoders' checks)
    met = struct.Struct("<BBBhHHhhhHB")

    def met_frame(i, raw):
        vals = [12, 0, 0, 1500, 450, 35000, 310, -420, 522, 32360, 5]
        vals[i] = raw
        return aimms.encode_frame(aimms.MET_ID, met.pack(*vals))

    def clip(x, lo, hi):
        return int(max(lo, min(hi, x))) if math.isfinite(x) else (hi if x > 0 else lo)

    t["aimms"] += [
        ("temperature", "T_air", lambda x: met_frame(3, clip((x - 273.15) * 100, -32768, 32767))),
        ("rh", "rh", lambda x: met_frame(4, clip(x * 1000, 0, 65535))),
        ("p_static", "p_si", lambda x: met_frame(5, clip(x / 2, 0, 65535))),
        ("wind_n", "wind", lambda x: met_frame(6, clip(x * 100, -32768, 32767))),
        ("wind_dir", "heading", lambda x: met_frame(9, clip(x * _DEG * 100, 0, 65535))),
    ]
    lay = aimms._Layout(aimms.AIMMS30_STATE_TABLE)

    def state_frame(name, x):
        vals = {"utc_hour": 12, "utc_minute": 0, "utc_second": 0}
        raw = []
        for nm, code, scale in zip(lay.value_names, lay.value_codes, lay.value_scales):
            if nm in vals:
                raw.append(vals[nm])
            elif nm == name:
                raw.append(float(x) / scale if code in "fd" else clip(x / scale, -32768, 32767))
            else:
                raw.append(0.0 if code in "fd" else 0)
        try:
            payload = lay.struct.pack(*raw)
        except (struct.error, OverflowError):  # float32 overflow: the packet cannot hold it
            payload = lay.struct.pack(
                *[
                    r if not (isinstance(r, float) and abs(r) > 3e38) else math.copysign(math.inf, r)
                    for r in raw
                ]
            )
        return aimms.encode_frame(aimms.STATE_ID, payload)

    for name, lim in (
        ("lat", "lat"),
        ("lon", "lon"),
        ("alt", "alt"),
        ("heading", "heading"),
        ("roll", "roll"),
        ("v_n", "v_n"),
        ("tas", "tas"),
        ("w_wind", "w_wind"),
        ("sideslip", "flow_angle"),
    ):
        t["aimms"].append((name, lim, lambda x, n=name: state_frame(n, x)))
    return t


def fuzz_out_of_range(kind: str, per_field: int = 20, seed: int = 1) -> dict:
    """Valid-checksum frames of ``kind`` with one out-of-range value each: how many pass as valid."""
    cls = SPEC[kind][0]
    rng = random.Random(f"oor-{seed}-{kind}")
    parser = cls()
    fed = passed = rejected_parser = rejected_stamp = other = unrepresentable = 0
    examples = []
    for field, lim, wire in _templates()[kind]:
        for x in _bad_values(rng, lim, per_field):
            frame = wire(x)
            recs = parser.feed(frame, 1.7e9)
            fed += 1
            if lim == "gps_week":
                ok = bool(recs)
            elif not recs:
                other += 1  # e.g. a lat/lon the ddmm field or a packet field cannot hold: not decoded
                continue
            elif lim == "sample_time":
                clock = cls.make_sample_clock()
                ok = clock.stamp(getattr(recs[0], field), 1.7e9) == clock.stamp(
                    getattr(recs[0], field), 1.7e9
                )
                if not ok:
                    rejected_stamp += 1
                    continue
            else:
                v = getattr(recs[0], field)
                lo, hi = LIMITS[lim].lo, LIMITS[lim].hi
                if v == v and lo <= v <= hi:
                    unrepresentable += 1  # the wire format clipped it into the range (AIMMS integers)
                    continue
                ok = v == v
            if ok:
                passed += 1
                if len(examples) < 3:
                    examples.append(frame)
            else:
                rejected_parser += 1
    c = parser.counters
    return {
        "kind": kind,
        "fed": fed,
        "passed": passed,
        "rejected_parser": rejected_parser,
        "rejected_stamp": rejected_stamp,
        "not_decoded": other,
        "clipped_by_format": unrepresentable,
        "out_of_range": c["out_of_range"],
        "internal_errors": c["internal_errors"],
        "examples": examples,
    }


def _fmt_oor(r: dict) -> str:
    return (
        f"{r['kind']:9s} out-of-range frames {r['fed']:5d}: passed as valid {r['passed']} (aim 0) | rejected at the "
        f"parser {r['rejected_parser']}, at the stamping {r['rejected_stamp']}, not decoded {r['not_decoded']}, "
        f"clipped into range by the wire format {r['clipped_by_format']} | internal {r['internal_errors']}"
        + (f" | e.g. {r['examples'][0]!r}" if r["examples"] else "")
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--frames",
        type=int,
        default=1_000_000,
        help="frame slots in total over all parsers (default 1,000,000)",
    )
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--parsers", default=",".join(KINDS), help=f"comma-separated subset of {','.join(KINDS)}")
    ap.add_argument(
        "--bench", action="store_true", help="also print clean-stream parse rates per sentence type"
    )
    a = ap.parse_args(argv)
    kinds = tuple(k.strip() for k in a.parsers.split(",") if k.strip())
    bad = [k for k in kinds if k not in SPEC]
    if bad or a.frames < 1:
        print(f"error: unknown parser(s) {bad} or --frames < 1", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = run(a.frames, a.seed, kinds, verbose=True)
    tot = sum(r["frames"] for r in res)
    tp = sum(r["parse_s"] for r in res)
    print(
        f"total: {tot} frames, parse {tp:.2f} s ({tot / tp:,.0f} frames/s), wall {time.perf_counter() - t0:.1f} s"
    )
    ok = all(r["ok"] for r in res)
    if a.bench:
        for name, label, rate in bench_clean():
            print(f"clean {name:12s} {label:13s} {rate:10,.0f} frames/s ({1e6 / rate:5.1f} us/frame)")
    oor = [fuzz_out_of_range(k, seed=a.seed) for k in kinds]
    for r in oor:
        print(_fmt_oor(r))
    n_pass = sum(r["passed"] for r in oor)
    print(f"out-of-range frames: {sum(r['fed'] for r in oor)} fed, {n_pass} passed as valid (aim 0)")
    ok = ok and n_pass == 0 and all(r["internal_errors"] == 0 for r in oor)
    print(
        "PASS"
        if ok
        else "FAIL: an intact frame was lost, the safety net fired or an out-of-range value passed"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
