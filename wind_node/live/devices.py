"""Simulated serial devices: a flight's readings encoded in the drivers' byte formats and written,
at the recorded pace, into pseudo-terminals that the real driver nodes read.

``encode_events(streams, truth)`` turns physics streams (``wind_node.analysis.sim`` readings, or any
streams of the README's data model) into time-ordered ``(t, device, bytes)`` events:

- ``probe``: one ``$PSCAN`` line per probe scan (device clock = seconds since the first scan;
  the housing temperature and humidity interpolated to the scan times);
- ``ins``: one ``$VNINS`` line (GPS week / time of week of the sample, attitude, position
  interpolated from the fix stream, NED velocity) followed by one ``$VNYMR`` line (attitude,
  specific force, body rates) per INS sample;
- ``aimms``: with a truth, an AIMMS-20 met packet at 20 Hz (the true wind as the AIMMS's own
  solution, static temperature, humidity, static pressure).

``SimulatedDevices`` owns one pty per device behind a stable symlink and a thread that writes the
events at ``rate`` x real time (``loop`` repeats the flight with the device clocks running on).
"""

from __future__ import annotations

import os
import threading
import time
import tty
from collections import deque
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from wind_node.io.parsers.aimms import STATUS_GPS_GOOD, STATUS_WIND_VALID, encode_met
from wind_node.io.parsers.probe_scan import encode_pscan
from wind_node.io.parsers.vectornav import encode_vnins, encode_vnymr

GPS_EPOCH_UNIX = 315964800.0
GPS_LEAP_S = 18.0
DEVICES = ('probe', 'ins', 'aimms')


def _interp(t, ts, x):
    return np.interp(t, ts, x) if len(ts) else np.full(len(t), np.nan)


def gps_week_tow(t_unix: float) -> tuple[int, float]:
    g = t_unix - GPS_EPOCH_UNIX + GPS_LEAP_S
    week = int(g // 604800.0)
    return week, g - week * 604800.0


class FlightEncoder:
    """Byte frames of one flight, per device, on demand (``frames(device, i, t_shift)``)."""

    def __init__(
        self, streams: dict, truth: dict | None = None, devices: tuple = DEVICES, aimms_rate: float = 20.0
    ) -> None:
        self.devices = [d for d in devices if d in DEVICES]
        self.s = streams
        pr = streams['probe']
        self.t = {}
        if 'probe' in self.devices:
            tp = np.asarray(pr['t'], float)
            self.t['probe'] = tp
            te = streams.get('temperature', {})
            hu = streams.get('humidity', {})
            self.T = _interp(tp, np.asarray(te.get('t', []), float), np.asarray(te.get('T_total', []), float))
            self.rh = _interp(tp, np.asarray(hu.get('t', []), float), np.asarray(hu.get('rh', []), float))
        if 'ins' in self.devices:
            ti = np.asarray(streams['attitude']['t'], float)
            vel = streams['velocity']
            if not np.array_equal(np.asarray(vel['t'], float), ti):
                raise ValueError('simulated INS: attitude and velocity need one time grid')
            fx = streams.get('fix', {})
            tf = np.asarray(fx.get('t', []), float)
            self.t['ins'] = ti
            self.lat = _interp(ti, tf, np.asarray(fx.get('lat', []), float))
            self.lon = _interp(ti, tf, np.asarray(fx.get('lon', []), float))
            self.alt = _interp(ti, tf, np.asarray(fx.get('alt', []), float))
        if 'aimms' in self.devices:
            if truth is None:
                self.devices.remove('aimms')
            else:
                tt = np.asarray(truth['t'], float)
                step = max(1, int(round((tt[1] - tt[0]) ** -1 / aimms_rate))) if len(tt) > 1 else 1
                self.aidx = np.arange(0, len(tt), step)
                self.t['aimms'] = tt[self.aidx]
                self.truth = truth
        self.t0 = float(min(v[0] for v in self.t.values()))
        self.t1 = float(max(v[-1] for v in self.t.values()))
        self.duration = self.t1 - self.t0

    def count(self, device: str) -> int:
        return len(self.t[device])

    def frames(self, device: str, i: int, shift: float = 0.0) -> bytes:
        """Bytes of sample ``i`` of ``device``; ``shift`` (s) moves the device clocks on (loops)."""
        s = self.s
        if device == 'probe':
            pr = s['probe']
            return encode_pscan(
                i,
                float(pr['t'][i]) - self.t0 + shift,
                float(pr['p_si'][i]),
                float(pr['q_ci'][i]),
                float(pr['dp_alpha'][i]),
                float(pr['dp_beta'][i]),
                float(self.T[i]),
                float(self.rh[i]),
            )
        if device == 'ins':
            a, v = s['attitude'], s['velocity']
            t = float(a['t'][i]) + shift
            week, tow = gps_week_tow(t)
            yaw = float(a['heading'][i])
            pitch, roll = float(a['pitch'][i]), float(a['roll'][i])
            ins = encode_vnins(
                tow,
                week,
                0x0002,
                yaw,
                pitch,
                roll,
                float(self.lat[i]),
                float(self.lon[i]),
                float(self.alt[i]),
                float(v['v_n'][i]),
                float(v['v_e'][i]),
                float(v['v_d'][i]),
            )
            acc = [float(a[k][i]) if k in a else 0.0 for k in ('a_x', 'a_y', 'a_z')]
            ymr = encode_vnymr(
                yaw, pitch, roll, 0.0, 0.0, 0.0, *acc, float(a['p'][i]), float(a['q'][i]), float(a['r'][i])
            )
            return ins + ymr
        if device == 'aimms':
            k = int(self.aidx[i])
            tr = self.truth
            t = float(tr['t'][k]) + shift
            utc = t % 86400.0
            return encode_met(
                utc,
                float(tr['T_s'][k]),
                float(np.clip(tr['rh'][k], 0, 1)),
                float(tr['p_s'][k]),
                float(tr['v'][k]),
                float(tr['u'][k]),
                status=STATUS_WIND_VALID | STATUS_GPS_GOOD,
            )
        raise ValueError(f'unknown device {device!r}')

    def events(self, shift: float = 0.0) -> Iterator[tuple[float, str, int]]:
        """Yield ``(t, device, index)`` in time order (ties: probe, ins, aimms)."""
        order = []
        for d in self.devices:
            t = self.t[d] + shift
            order.append((t, np.full(len(t), DEVICES.index(d)), np.arange(len(t))))
        t = np.concatenate([o[0] for o in order])
        dev = np.concatenate([o[1] for o in order])
        idx = np.concatenate([o[2] for o in order])
        srt = np.lexsort((dev, t))
        for tt, dd, ii in zip(t[srt].tolist(), dev[srt].tolist(), idx[srt].tolist()):
            yield tt, DEVICES[dd], ii


class _Pty:
    def __init__(self, link: Path):
        self.link = link
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        if link.is_symlink() or link.exists():
            link.unlink()
        os.symlink(os.ttyname(self.slave), link)
        os.set_blocking(self.master, False)
        self.dropped = 0

    def write(self, data: bytes) -> None:
        try:
            os.write(self.master, data)
        except BlockingIOError:
            self.dropped += len(data)  # nobody reading and the pty buffer full: a real UART too
        except OSError:
            self.dropped += len(data)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self.link.unlink()
        except OSError:
            pass


class SimulatedDevices:
    """Pseudo-terminals fed with a flight (see the module docstring). ``paths[device]`` is the
    port to give the driver. ``start()``, ``stop()``; ``done`` is set when the flight ended."""

    def __init__(
        self,
        encoder: FlightEncoder,
        directory: str | os.PathLike,
        rate: float = 1.0,
        loop: bool = False,
        duration: float | None = None,
    ) -> None:
        if not rate > 0:
            raise ValueError('simulated devices need a rate > 0')
        self.enc = encoder
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.rate = float(rate)
        self.loop = bool(loop)
        self.duration = duration
        self.ptys = {d: _Pty(self.dir / f'sim_{d}') for d in encoder.devices}
        self.paths = {d: str(p.link) for d, p in self.ptys.items()}
        self.written = {d: 0 for d in encoder.devices}
        self.sim_time = None
        # (monotonic s the frame was due, s it was written after that) of the latest writes: a
        # benchmark tells the feeder's own lateness from the graph's
        self.lateness: deque[tuple[float, float]] = deque(maxlen=200_000)
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='sim-devices', daemon=True)

    def start(self) -> SimulatedDevices:
        self._thread.start()
        return self

    def _run(self) -> None:
        enc = self.enc
        t_wall0 = time.monotonic()
        shift = 0.0
        period = enc.duration + 1.0 / 100.0
        try:
            while not self._stop.is_set():
                for t, dev, i in enc.events(0.0):
                    elapsed = (t - enc.t0 + shift) / self.rate
                    if self.duration is not None and (t - enc.t0 + shift) > self.duration:
                        return
                    due = t_wall0 + elapsed
                    wait = due - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        return
                    self.ptys[dev].write(enc.frames(dev, i, shift))
                    self.lateness.append((due, time.monotonic() - due))
                    self.written[dev] += 1
                    self.sim_time = t + shift
                if not self.loop:
                    return
                shift += period
        finally:
            self.done.set()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        for p in self.ptys.values():
            p.close()

    @property
    def dropped(self) -> dict:
        return {d: p.dropped for d, p in self.ptys.items()}
