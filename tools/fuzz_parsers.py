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

from wind_node.drivers import aimms, nmea, novatel, probe_scan, vectornav  # noqa: E402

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
                utc_s=tag, temperature=rng.uniform(220, 310), rh=rng.uniform(0, 1), p_static=2.0 * praw,
                wind_n=rng.uniform(-60, 60), wind_e=rng.uniform(-60, 60), status=rng.randrange(8),
            )
            pool.append((f, ("M", tag, praw)))
        else:
            alt = rng.randrange(-300, 15000)
            f = aimms.encode_state(
                tag, lat=rng.uniform(-90, 90), lon=rng.uniform(-180, 180), alt=alt,
                v_n=rng.uniform(-200, 200), v_e=rng.uniform(-200, 200), v_d=rng.uniform(-20, 20),
                roll=rng.uniform(-1, 1), pitch=rng.uniform(-0.5, 0.5), heading=rng.uniform(0, 6.28),
                tas=rng.uniform(30, 250), w_wind=rng.uniform(-10, 10), sideslip=rng.uniform(-0.2, 0.2),
                aoa_ratio=rng.uniform(-1, 1), sideslip_ratio=rng.uniform(-1, 1),
            )
            pool.append((f, ("S", tag, alt)))
    return pool


def _key_aimms(r):
    if isinstance(r, aimms.AimmsMet):
        return ("M", int(r.t_sample), round(r.p_static / 2.0))
    if isinstance(r, aimms.AimmsState):
        return ("S", int(r.t_sample), round(r.alt))
    return None


def _pool_nmea(rng: random.Random) -> list:
    pool = []
    for tag in range(POOL):
        k = rng.randrange(5)
        t = 3600.0 + tag * 0.01
        if k == 0:
            f = nmea.encode_gga(
                t, rng.uniform(-89, 89), rng.uniform(-179, 179), rng.uniform(-100, 12000), rng.uniform(-100, 80),
                quality=rng.choice((1, 2, 4, 5)), n_sat=rng.randrange(4, 30), hdop=rng.uniform(0.5, 5),
                talker=rng.choice(("GP", "GN", "IN")),
            )
            pool.append((f, ("GGA", tag)))
        elif k == 1:
            f = nmea.encode_vtg(tag * 0.01 * _D, rng.uniform(0, 250), rng.uniform(0, 6.2))
            pool.append((f, ("VTG", tag)))
        elif k == 2:
            pool.append((nmea.encode_hdt(tag * 0.01 * _D, talker="GN"), ("HDT", tag)))
        elif k == 3:
            f = nmea.encode_gst(t, *(rng.uniform(0, 5) for _ in range(3)), rng.uniform(0, 3), *(rng.uniform(0, 5) for _ in range(3)))
            pool.append((f, ("GST", tag)))
        else:
            f = nmea.encode_pashr(
                t, rng.uniform(0, 6.28), rng.uniform(-1, 1), rng.uniform(-0.5, 0.5), rng.uniform(-1, 1),
                rng.uniform(0, 0.01), rng.uniform(0, 0.01), rng.uniform(0, 0.01),
            )
            pool.append((f, ("PASHR", tag)))
    return pool


def _key_nmea(r):
    if isinstance(r, (nmea.NmeaVTG,)):
        return ("VTG", round(math.degrees(r.course) * 100))
    if isinstance(r, nmea.NmeaHDT):
        return ("HDT", round(math.degrees(r.heading) * 100))
    name = type(r).__name__[4:].upper()
    return (name, round((r.t_sample - 3600.0) * 100))


def _pool_vn(rng: random.Random) -> list:
    pool = []
    for tag in range(POOL):
        k = rng.random()
        crc = rng.random() < 0.5
        if k < 0.45:
            f = vectornav.encode_vnins(
                1000.0 + tag * 0.005, 2300, rng.randrange(1 << 16), rng.uniform(-3.1, 3.1), rng.uniform(-1, 1),
                rng.uniform(-1.5, 1.5), rng.uniform(-89, 89), rng.uniform(-179, 179), rng.uniform(-100, 12000),
                rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(-20, 20), 0.01, 2.5, 0.1, crc16=crc,
            )
            pool.append((f, ("INS", tag)))
        elif k < 0.95:
            f = vectornav.encode_vnymr(
                (-180 + tag * 0.05) * _D, rng.uniform(-1, 1), rng.uniform(-1, 1), *(rng.uniform(-6e-5, 6e-5) for _ in range(3)),
                *(rng.uniform(-30, 30) for _ in range(3)), *(rng.uniform(-3, 3) for _ in range(3)), crc16=crc,
            )
            pool.append((f, ("YMR", tag)))
        else:
            from wind_node.drivers.framing import nmea_wrap

            pool.append((nmea_wrap(f"VNRRG,{rng.randrange(100):02d},{rng.randrange(1000)}", crc16=crc), None))
    return pool


def _key_vn(r):
    if isinstance(r, vectornav.VnINS):
        return ("INS", round((r.t_sample - 1000.0) / 0.005))
    if isinstance(r, vectornav.VnYMR):
        return ("YMR", round((math.degrees(r.yaw) + 180) / 0.05))
    return None


def _pool_pscan(rng: random.Random) -> list:
    return [
        (
            probe_scan.encode_pscan(
                tag, tag * 0.01, rng.uniform(15000, 105000), rng.uniform(0, 20000), rng.uniform(-2000, 2000),
                rng.uniform(-2000, 2000), rng.uniform(220, 320), rng.uniform(0, 1),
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
                2300, 1000.0 + tag * 0.005, rng.uniform(-89, 89), rng.uniform(-179, 179), rng.uniform(-100, 12000),
                rng.uniform(-200, 200), rng.uniform(-200, 200), rng.uniform(-20, 20), rng.uniform(-1, 1),
                rng.uniform(-0.5, 0.5), rng.uniform(0, 6.28),
            )
        else:
            body = (f"RAWIMUSA,2300,{1000.0 + tag * 0.005:.3f};2300,{1000.0 + tag * 0.005:.6f},{rng.randrange(1 << 32):08x},"
                    + ",".join(str(rng.randint(-(1 << 31), (1 << 31) - 1)) for _ in range(6))).encode()
            f = b"%" + body + b"*%08x\r\n" % novatel.novatel_crc32(body)
        pool.append((f, ("N", tag)))
    return pool


def _key_novatel(r):
    return ("N", round((r.t_sample - 1000.0) / 0.005))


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
        return bytes(rng.choice(rich) if rng.random() < 0.6 else rng.randrange(256) for _ in range(rng.randint(1, 48)))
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
        "ok": al.missed_unexplained == 0 and c["internal_errors"] == 0 and (kind == "aimms" or al.missed_explained == 0),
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
        "VNINS": (vectornav.VectorNavParser, vectornav.encode_vnins(1.0, 2000, 0x0101, 0.1, 0.2, 0.3, 50.0, 8.0, 100.0, 1, 2, 3)),
        "VNYMR crc16": (vectornav.VectorNavParser, vectornav.encode_vnymr(0.1, 0.2, 0.3, 1e-5, 2e-5, 3e-5, 0, 0, -9.81, 0.01, 0.02, 0.03, crc16=True)),
        "PSCAN": (probe_scan.ProbeScanParser, probe_scan.encode_pscan(1, 0.01, 7e4, 4e3, 10, -5, 280, 0.4)),
    }
    out = []
    for name, (cls, f) in cases.items():
        data = f * n
        for label, chunks in (("4 KiB reads", [data[i : i + 4096] for i in range(0, len(data), 4096)]), ("1 frame/read", [f] * n)):
            p = cls()
            t0 = time.perf_counter()
            k = sum(len(p.feed(c, 0.0)) for c in chunks)
            dt = time.perf_counter() - t0
            if k != n:
                raise AssertionError(f"{name}: {k} of {n} frames decoded")
            out.append((name, label, n / dt))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=1_000_000, help="frame slots in total over all parsers (default 1,000,000)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--parsers", default=",".join(KINDS), help=f"comma-separated subset of {','.join(KINDS)}")
    ap.add_argument("--bench", action="store_true", help="also print clean-stream parse rates per sentence type")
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
    print(f"total: {tot} frames, parse {tp:.2f} s ({tot / tp:,.0f} frames/s), wall {time.perf_counter() - t0:.1f} s")
    ok = all(r["ok"] for r in res)
    if a.bench:
        for name, label, rate in bench_clean():
            print(f"clean {name:12s} {label:13s} {rate:10,.0f} frames/s ({1e6 / rate:5.1f} us/frame)")
    print("PASS" if ok else "FAIL: an intact frame was lost or the safety net fired")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
