"""Five-hole-probe pressure transducer scan stream (100 Hz) — ``$PSCAN`` lines.

**ASSUMED FORMAT — not from a vendor document.** No vendor format for the
probe's transducer box is known; windcomp defines this one (see
:data:`PSCAN_FORMAT_DOC`), and the simulator/replay produce it with
:func:`encode_pscan`. A real transducer unit needs either a firmware/bridge that
emits it or its own parser.
"""

from __future__ import annotations

from typing import NamedTuple

from wind_node.io.parsers.framing import LineParser, fmt_num, fnum, nmea_wrap, range_checks
from wind_node.io.parsers.stamping import SampleClock
from wind_node.physics.constants import T0_C

__all__ = ["ProbeScanParser", "PScan", "encode_pscan", "scan_record", "PSCAN_FORMAT_DOC", "SEQ_MODULUS"]

SEQ_MODULUS = 65536

PSCAN_FORMAT_DOC = """\
$PSCAN line format (ASSUMED by windcomp, NOT from a vendor document)

  $PSCAN,<seq>,<t_sample_s>,<p_static_Pa>,<q_c_Pa>,<dp_alpha_Pa>,<dp_beta_Pa>,<T_total_degC>,<rh_0_1>*hh<CR><LF>

  seq           decimal integer 0..65535, +1 per scan, wraps to 0 (detects dropped scans)
  t_sample_s    device sample clock of the scan, s (monotonic, e.g. since power-up), 6 decimals
  p_static_Pa   indicated static pressure p_si, Pa, 2 decimals
  q_c_Pa        indicated dynamic pressure q_ci (centre port minus static), Pa, 3 decimals
  dp_alpha_Pa   vertical differential pressure, Pa, + for + angle of attack, 3 decimals
  dp_beta_Pa    horizontal differential pressure, Pa, + for + sideslip (flow from starboard), 3 decimals
  T_total_degC  total air temperature in the probe housing, degC, 3 decimals
  rh_0_1        relative humidity, 0..1, 4 decimals
  hh            NMEA checksum: XOR of the characters between '$' and '*', two uppercase hex digits

  An empty field is a missing channel (decoded as NaN); a value outside its physical range
  (wind_node.physics.limits) is rejected: NaN, counted out_of_range. All four pressures are
  of one scan (one sample instant). Nominal rate 100 Hz. Max line length 128.
  Example: $PSCAN,17,12.340000,70000.00,4500.000,12.500,-3.250,15.000,0.4500*hh
"""


class PScan(NamedTuple):
    """One probe scan (SI units). Pressures of one sample instant."""

    t_rx: float  #: host receive time, s
    t_sample: float  #: device sample clock, s
    seq: int  #: scan counter 0..65535
    p_si: float  #: indicated static pressure, Pa
    q_ci: float  #: indicated dynamic pressure, Pa
    dp_alpha: float  #: Pa, + for + alpha
    dp_beta: float  #: Pa, + for + beta
    T_total: float  #: total temperature, K
    rh: float  #: relative humidity, 0..1
    gap: int  #: (seq - previous seq) mod 65536: 1 contiguous, 0 duplicate, k>1: k-1 scans lost


class ProbeScanParser(LineParser):
    """``$PSCAN`` parser: ``feed(bytes) -> [PScan]``.

    Extra counters: ``dropped_scans`` (scans missing by the sequence counter),
    ``seq_duplicates``, ``seq_resets`` (counter went backwards: device restart).
    """

    max_len = 128
    decoders = {"PSCAN": "_scan_line"}
    extra_counters = ("dropped_scans", "seq_duplicates", "seq_resets")

    def __init__(self, max_len: int | None = None) -> None:
        super().__init__(max_len)
        self._last_seq: int | None = None

    @staticmethod
    def make_sample_clock(**kw: float | None) -> SampleClock:
        """SampleClock for the scan clock (no wrap; a reset is a clock jump)."""
        return SampleClock(**kw)

    def _scan_line(self, f: list[str], t_rx: float):
        if len(f) != 9:
            self.counters["length_errors"] += 1
            return None
        seq = int(f[1])
        if not 0 <= seq < SEQ_MODULUS:
            raise ValueError(f"seq {seq} out of range")
        rec_vals = (
            fnum(f[2]),
            fnum(f[3]),
            fnum(f[4]),
            fnum(f[5]),
            fnum(f[6]),
            fnum(f[7]) + T0_C,
            fnum(f[8]),
        )
        last = self._last_seq
        self._last_seq = seq
        gap = 1 if last is None else (seq - last) % SEQ_MODULUS
        c = self.counters
        if gap == 0:
            c["seq_duplicates"] += 1
        elif gap > SEQ_MODULUS // 2:
            c["seq_resets"] += 1
        elif gap > 1:
            c["dropped_scans"] += gap - 1
        t, p, q, da, db, T, rh = rec_vals
        return PScan(t_rx, t, seq, p, q, da, db, T, rh, gap)


range_checks(
    PScan,
    {
        "p_si": "p_si",
        "q_ci": "q_ci",
        "dp_alpha": "dp_alpha",
        "dp_beta": "dp_beta",
        "T_total": "T_total",
        "rh": "rh",
    },
)


def scan_record(t_ns: list, records: list, temperature: bool = True, humidity: bool = True) -> dict:
    """What a read of scans gives the graph (lists; the live driver's ``local_bus.PROBE_SCAN`` and
    the offline import alike): ``t_ns`` (stamps, ns) and the four pressures of every scan (NaN for
    a missing or rejected channel), and, where a scan carries them, ``temperature`` {t_ns,
    T_total (K)} and ``humidity`` {t_ns, rh}."""
    scan = {"t_ns": t_ns}
    if temperature:
        ok = [(t, r.T_total) for t, r in zip(t_ns, records) if r.T_total == r.T_total]
        if ok:
            scan["temperature"] = {"t_ns": [t for t, _ in ok], "T_total": [v for _, v in ok]}
    if humidity:
        ok = [(t, r.rh) for t, r in zip(t_ns, records) if r.rh == r.rh]
        if ok:
            scan["humidity"] = {"t_ns": [t for t, _ in ok], "rh": [v for _, v in ok]}
    for name in ("p_si", "q_ci", "dp_alpha", "dp_beta"):
        scan[name] = [getattr(r, name) for r in records]
    return scan


def encode_pscan(
    seq: int,
    t_sample: float,
    p_si: float,
    q_ci: float,
    dp_alpha: float,
    dp_beta: float,
    T_total: float,
    rh: float,
) -> bytes:
    """``$PSCAN`` line from SI values (T_total in K; written in degC). ``seq`` is
    taken modulo 65536. Resolution: 1 µs, 0.01 Pa (p_si), 0.001 Pa, 0.001 K, 1e-4."""
    body = ",".join(
        [
            "PSCAN",
            str(int(seq) % SEQ_MODULUS),
            fmt_num(t_sample, 6),
            fmt_num(p_si, 2),
            fmt_num(q_ci, 3),
            fmt_num(dp_alpha, 3),
            fmt_num(dp_beta, 3),
            fmt_num(T_total - T0_C, 3),
            fmt_num(rh, 4),
        ]
    )
    return nmea_wrap(body)
