"""Base of the serial driver nodes: port, reconnection, raw capture, replay fallback, diagnostics.

A driver node reads its port (pyserial ``serial_for_url``: a device, a pty, ``socket://``,
``loop://``) in its own thread, feeds every chunk to a parser of ``wind_node.io.parsers`` (plain
Python, no ROS) and publishes the records. The read thread never raises: a parser counts bad
bytes, a port error closes the port and reopens it with exponential back-off
(``reconnect_min_s`` doubling up to ``reconnect_max_s``).

Replay fallback (``replay``): ``always`` replays ``replay_file`` instead of the port; ``auto``
(default) replays it when the port is absent or has not given one valid frame within
``answer_timeout_s`` of start; ``never`` keeps trying the port. ``replay_file`` is a raw capture
(``.wcap``, fed through the same parser with its recorded receive times) or a recording (rosbag2
directory or ``.mcap``: the driver's own topics are republished as recorded). After the replay
ends (unless ``replay_loop``) the driver goes back to its port. The mode and the reason are on
/diagnostics.

Stamps (``stamping``): ``sample_clock`` (default) maps each record's device sample time to host
time with ``wind_node.io.parsers.stamping.SampleClock`` (arrival jitter removed); ``receive`` uses the
host receive time; ``device`` uses the device time plus ``device_epoch_s`` (devices whose clock is
absolute). Host time is ``time.time()`` (UTC seconds). A sample time that the stamping rejects
(out of the device clock's range: ``SampleClock``'s ``bad_sample_time``; or a stamp outside the
int32 seconds of a ROS time: ``bad_stamps``) drops that record only; both are on /diagnostics, as
are the parser's ``out_of_range`` values (``out_of_range FIELD`` by field).
"""

from __future__ import annotations

import datetime as _dt
import os
import struct
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclpy.node import Node

from msgs_adapters.ros import raw_stamp_ns
from msgs_adapters.topics import topic_spec
from wind_node.io.parsers.capture import CaptureWriter
from wind_node.io.parsers.stamping import stamp_to_ns
from wind_node.live.diagnostics import Diagnostics
from wind_node.live.graph import background
from wind_node.live.params import check_range, declare_parameters, node_kwargs
from wind_node.live.publishers import RawPublishers
from wind_node.live.replay import NS, bag_replay, capture_replay, is_capture

if TYPE_CHECKING:
    from rclpy.context import Context

    from wind_node.io.parsers.framing import StreamParser
    from wind_node.io.parsers.stamping import SampleClock
    from wind_node.live.graph import Ticker
    from wind_node.live.local_bus import LocalBus

COMMON_DEFAULTS = {
    'port': '',  # device path or pyserial URL; '' = no port
    'baud': 115200,
    'read_timeout_s': 0.1,
    'reconnect_min_s': 0.25,
    'reconnect_max_s': 5.0,
    'answer_timeout_s': 3.0,
    'replay': 'auto',  # auto | always | never
    'replay_file': '',  # .wcap capture or bag
    'replay_rate': 1.0,  # x real time; 0 = as fast as possible
    'replay_loop': False,
    'replay_time': 'recorded',  # recorded | now (shift the stamps to the present)
    'capture_dir': '',  # '' = no raw capture
    'stamping': 'sample_clock',  # sample_clock | receive | device
    'device_epoch_s': 0.0,
    'diagnostics_period_s': 1.0,
    'qos_depth': 1000,
    'wait_for_subscribers_s': 0.0,  # before reading: until each topic has a subscriber (recorder)
}


class _Stopped(Exception):
    pass


def _posix_reader(ser, timeout: float):
    """For a plain POSIX port (device, pty): a read of everything waiting in one select + one
    os.read (pyserial's ``in_waiting`` + ``read`` take four system calls per wake-up), with
    pyserial's own semantics: ``cancel_read`` wakes it, a readable port giving no data is a
    disconnection (SerialException). None for other port types (``socket://``, ``loop://``)."""
    import errno
    import select

    import serial
    import serial.serialposix as sp

    if type(ser) is not sp.Serial:
        return None
    fd = getattr(ser, 'fd', None)
    abort = getattr(ser, 'pipe_abort_read_r', None)
    if fd is None or abort is None:
        return None
    retry = (errno.EAGAIN, errno.EALREADY, errno.EWOULDBLOCK, errno.EINPROGRESS, errno.EINTR)
    wait = [fd, abort]

    def read() -> bytes:
        ready, _, _ = select.select(wait, [], [], timeout)
        if abort in ready:
            os.read(abort, 1000)
            return b''
        if not ready:
            return b''
        try:
            data = os.read(fd, 65536)
        except OSError as exc:
            if exc.errno in retry:
                return b''
            raise serial.SerialException(f'read failed: {exc}') from exc
        if not data:
            raise serial.SerialException(
                'device reports readiness to read but returned no data '
                '(device disconnected or multiple access on port?)'
            )
        return data

    return read


def _check_capture_dir(name: str, path: str) -> None:
    """ValueError unless ``path`` is (or can be made) a directory this process can write in:
    a capture that fails at the port's opening would lose the raw bytes."""
    import tempfile

    try:
        Path(path).mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        why = exc.strerror or str(exc)
        raise ValueError(f'{name}: parameter capture_dir {path}: not a writable directory ({why})') from None


def _utc_tag() -> str:
    return _dt.datetime.now(_dt.UTC).strftime('%Y%m%dT%H%M%S')


class SerialDriver(Node):
    """A serial driver node. Subclasses set ``DRIVER`` (diagnostic name), ``EXTRA_DEFAULTS``,
    and implement ``make_parser()``, ``setup()`` (publishers, clocks), ``on_records(records)``,
    ``reset()`` (after a reconnect) and ``own_topics()`` (topics for a bag replay)."""

    DRIVER = 'serial'
    EXTRA_DEFAULTS: dict = {}
    NEEDS_EXECUTOR = False  # publishes only, from its own thread

    def __init__(
        self,
        node_name: str,
        params: Mapping[str, Any] | None = None,
        *,
        context: Context | None = None,
        bus: LocalBus | None = None,
    ) -> None:
        super().__init__(node_name, context=context, **node_kwargs())
        self.p = declare_parameters(self, {**COMMON_DEFAULTS, **self.EXTRA_DEFAULTS}, params)
        self._check_params()
        # bus: in-process subscribers (the wind node of `windcomp run`) get the records first
        self.pubs = RawPublishers(self, self.p['qos_depth'], bus=bus)
        self.parser = self.make_parser()
        self.setup()
        self.diag = Diagnostics(self)
        self.mode = 'starting'
        self.reason = ''
        self.last_error = ''
        self.counters = {
            'reconnects': 0,
            'open_failures': 0,
            'read_errors': 0,
            'handler_errors': 0,
            'replays': 0,
            'replayed_messages': 0,
            'bad_stamps': 0,
        }
        self.capture: CaptureWriter | None = None
        self.capture_path = ''
        self.answered = False
        self._frames_prev = 0
        self._diag_prev = time.monotonic()
        self._t_start = time.monotonic()
        self._stop = threading.Event()
        self._serial = None
        self._next_diag = time.monotonic() + self.p['diagnostics_period_s']
        self._thread = threading.Thread(target=self._run, name=f'{node_name}-read', daemon=True)
        self._thread.start()

    # ---------------------------------------------------------------- subclass hooks
    def make_parser(self) -> StreamParser:  # pragma: no cover - abstract
        raise NotImplementedError

    def setup(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_records(self, records: list) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reset(self) -> None:
        """Forget stream state after a reconnect or a replay (sample clocks, pairing)."""

    def own_topics(self) -> list[str]:
        return list(self.pubs.pubs)

    # ---------------------------------------------------------------- parameters
    @classmethod
    def check_parameters(cls, name: str, params: Mapping[str, Any] | None) -> dict[str, Any]:
        """The parameters of a driver named ``name`` (defaults filled in), checked as the node
        checks them, without a node: ``windcomp run`` refuses a bad section before anything
        starts. ValueError (one line, starting with ``name``)."""
        from wind_node.live.params import coerce_parameter

        defaults = {**COMMON_DEFAULTS, **cls.EXTRA_DEFAULTS}
        params = dict(params or {})
        unknown = sorted(set(params) - set(defaults))
        if unknown:
            raise ValueError(
                f'{name}: unknown parameter(s) {", ".join(unknown)} '
                f'(known: {", ".join(sorted(defaults))})'
            )
        p = {k: coerce_parameter(name, k, params.get(k, d), d) for k, d in defaults.items()}
        cls.check_values(name, p)
        return p

    @classmethod
    def check_values(cls, name: str, p: Mapping[str, Any]) -> None:
        """ValueError (one line naming the node and the parameter) for a value out of range."""
        if p['replay'] not in ('auto', 'always', 'never'):
            raise ValueError(f'{name}: replay must be auto, always or never, not {p["replay"]!r}')
        if p['replay'] == 'always' and not p['replay_file']:
            raise ValueError(f'{name}: replay is always but replay_file is empty')
        if p['replay_file'] and not os.path.exists(p['replay_file']):
            raise ValueError(f'{name}: replay_file {p["replay_file"]} does not exist')
        if p['stamping'] not in ('sample_clock', 'receive', 'device'):
            raise ValueError(f'{name}: stamping must be sample_clock, receive or device')
        if p['replay_time'] not in ('recorded', 'now'):
            raise ValueError(f'{name}: replay_time must be recorded or now')
        # (key, lowest, highest, lowest allowed itself); NaN and infinities fail every bound
        for key, lo, hi, lo_ok in (
            ('baud', 0, 100_000_000, False),
            ('read_timeout_s', 0.0, 60.0, False),  # 0 would make the read loop spin
            ('reconnect_min_s', 0.0, 3600.0, False),
            ('reconnect_max_s', 0.0, 3600.0, False),
            ('answer_timeout_s', 0.0, 86400.0, True),
            ('replay_rate', 0.0, 1e6, True),
            ('device_epoch_s', -1e10, 1e10, True),
            ('diagnostics_period_s', 0.0, 1e7, False),  # 1e7: off, in tests
            ('qos_depth', 0, 1_000_000, False),  # rclpy refuses < 0, warns at 0
            ('wait_for_subscribers_s', 0.0, 3600.0, True),
            *cls.RANGES,
        ):
            check_range(name, key, p[key], lo, hi, lo_ok)
        if p['reconnect_max_s'] < p['reconnect_min_s']:
            raise ValueError(f'{name}: need 0 < reconnect_min_s <= reconnect_max_s')
        if p['capture_dir']:
            _check_capture_dir(name, p['capture_dir'])
        cls.check_extra(name, p)

    # (key, lowest, highest, lowest allowed itself) of a subclass's own numeric parameters
    RANGES: tuple = ()

    @classmethod
    def check_extra(cls, name: str, p: Mapping[str, Any]) -> None:
        """A subclass's checks of its other parameters (ValueError starting with ``name``)."""

    def _check_params(self) -> None:
        self.check_values(self.get_name(), self.p)

    # ---------------------------------------------------------------- stamping
    def stamp_ns(self, clock: SampleClock | None, t_sample: float, t_rx: float) -> int | None:
        """Header stamp (ns) of a record, None when it is rejected: see the module docstring
        (``stamping``)."""
        mode = self.p['stamping']
        if mode == 'sample_clock' and clock is not None:
            s = clock.stamp(t_sample, t_rx)
        elif mode == 'device' and t_sample == t_sample:
            s = t_sample + self.p['device_epoch_s']
        else:
            s = t_rx
        t = stamp_to_ns(s)
        if t is None and s == s:  # NaN: rejected and counted by the clock
            self.counters['bad_stamps'] += 1
        return t

    # ---------------------------------------------------------------- thread
    def stop(self) -> None:
        """Stop the read thread and close the port and the capture (idempotent)."""
        self._stop.set()
        ser = self._serial
        if ser is not None:
            try:
                ser.cancel_read()
            except Exception:  # noqa: BLE001 - not every port type cancels
                pass
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(5.0)
        self._close_capture()

    close = stop

    def _sleep(self, dt: float) -> None:
        """Sleep ``dt`` s (raising _Stopped on stop), publishing diagnostics when due."""
        end = time.monotonic() + max(0.0, dt)
        while True:
            now = time.monotonic()
            self._diagnostics_due(now)
            left = end - now
            if left <= 0:
                break
            if self._stop.wait(min(left, max(0.0, self._next_diag - now) + 1e-3)):
                raise _Stopped
        if self._stop.is_set():
            raise _Stopped

    def use_ticker(self, ticker: Ticker) -> None:
        """Publish the diagnostics from ``ticker`` (the graph's periodic thread) instead of the
        read thread: building the message (~1-2 ms of CPU on a busy graph) then never delays
        the read that follows."""
        self._next_diag = float('inf')
        ticker.add(self.p['diagnostics_period_s'], self._publish_diagnostics, owner=self)

    def _diagnostics_due(self, now: float) -> None:
        # published from the read thread (unless ``use_ticker``): a driver node needs no
        # executor (fewer wake-ups)
        if now >= self._next_diag:
            self._next_diag = now + self.p['diagnostics_period_s']
            self._publish_diagnostics()

    def _run(self) -> None:
        try:
            deadline = time.monotonic() + self.p['wait_for_subscribers_s']
            while time.monotonic() < deadline and not all(self.pubs.heard(t) for t in self.pubs.pubs):
                self._sleep(0.02)
            self._loop()
        except _Stopped:
            pass
        except Exception as exc:  # noqa: BLE001 - the thread must report, not die silently
            self.mode = 'failed'
            self.last_error = f'{type(exc).__name__}: {exc}'
            self.get_logger().error(f'read thread failed: {self.last_error}')
        finally:
            self._close_port()
            self._close_capture()

    def _loop(self) -> None:
        p = self.p
        backoff = p['reconnect_min_s']
        fallback_done = False
        while not self._stop.is_set():
            if p['replay'] == 'always' or (
                p['replay'] == 'auto'
                and p['replay_file']
                and not fallback_done
                and not self.answered
                and time.monotonic() - self._t_start >= p['answer_timeout_s']
            ):
                if p['replay'] == 'always':
                    self.reason = 'replay requested'
                before = self.counters['replayed_messages']
                self._replay()
                if p['replay_loop']:
                    if self.counters['replayed_messages'] == before:
                        # an empty or unreadable file: looping it at once would spin a core
                        self.reason = f'replay of {p["replay_file"]} gave nothing; again in {backoff:.2f} s'
                        self._sleep(backoff)
                        backoff = min(backoff * 2.0, p['reconnect_max_s'])
                    continue
                fallback_done = True
                if p['replay'] == 'always':
                    self.mode = 'replay finished'
                    while True:
                        self._sleep(1.0)  # diagnostics go on until the node stops
                self.reason = f'replay of {p["replay_file"]} finished; back to the port'
            if not p['port']:
                self.mode = 'no port'
                self.reason = 'no port configured'
                self._sleep(min(p['reconnect_max_s'], 0.5))
                continue
            try:
                ser = self._open()
            except Exception as exc:  # noqa: BLE001 - absent port, permission, bad URL
                self.counters['open_failures'] += 1
                self.mode = 'port absent'
                self.last_error = f'{type(exc).__name__}: {exc}'.splitlines()[0][:160]
                self.reason = f'cannot open {p["port"]}; retry in {backoff:.2f} s'
                self._sleep(self._until_fallback(backoff))
                backoff = min(backoff * 2.0, p['reconnect_max_s'])
                continue
            self.mode = 'live'
            self.reason = f'reading {p["port"]}'
            result = self._read_loop(ser)
            self._close_port()
            self._close_capture()
            self.parser.flush()
            self.reset()
            if result == 'error':
                self.counters['reconnects'] += 1
                self.mode = 'reconnecting'
                self.reason = f'{p["port"]} failed ({self.last_error}); reopen in {backoff:.2f} s'
                self._sleep(backoff)
                backoff = min(backoff * 2.0, p['reconnect_max_s'])
            elif result == 'silent':
                self.mode = 'silent'
                self.reason = f'{p["port"]} gave no valid frame in {p["answer_timeout_s"]} s'
            if self.answered:
                backoff = p['reconnect_min_s']

    def _until_fallback(self, backoff: float) -> float:
        """Sleep time before the next open attempt, cut short when the fallback is due."""
        p = self.p
        if p['replay'] == 'auto' and p['replay_file'] and not self.answered:
            left = p['answer_timeout_s'] - (time.monotonic() - self._t_start)
            return max(0.0, min(backoff, left))
        return backoff

    def _open(self):
        import serial

        p = self.p
        ser = serial.serial_for_url(
            p['port'], baudrate=p['baud'], timeout=p['read_timeout_s'], do_not_open=True
        )
        ser.open()
        self._serial = ser
        if p['capture_dir']:
            try:
                self._open_capture()
            except OSError as exc:  # the port is fine: read it, say the capture failed
                self.last_error = f'capture: {exc}'.splitlines()[0][:160]
                self.get_logger().error(f'capture into {p["capture_dir"]} failed: {exc}')
        return ser

    def _close_port(self) -> None:
        ser, self._serial = self._serial, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass

    def _open_capture(self) -> None:
        p = self.p
        Path(p['capture_dir']).mkdir(parents=True, exist_ok=True)
        path = Path(p['capture_dir']) / f'{self.get_name()}_{_utc_tag()}.wcap'
        k = 1
        while path.exists():
            path = path.with_name(f'{self.get_name()}_{_utc_tag()}_{k}.wcap')
            k += 1
        self.capture = CaptureWriter(
            path, meta={'source': self.DRIVER, 'node': self.get_name(), 'port': p['port'], 'baud': p['baud']}
        )
        self.capture_path = str(path)

    def _close_capture(self) -> None:
        cap, self.capture = self.capture, None
        if cap is not None:
            try:
                cap.close()
            except Exception:  # noqa: BLE001
                pass

    def _read_loop(self, ser) -> str:
        """Read until stop ('stop'), a port error ('error') or no answer in time ('silent')."""
        import serial

        p = self.p
        opened = time.monotonic()
        fast = _posix_reader(ser, p['read_timeout_s'])
        while not self._stop.is_set():
            try:
                if fast is not None:
                    data = fast()
                else:
                    n = ser.in_waiting
                    data = ser.read(n or 1)
                    if data and not n:
                        more = ser.in_waiting
                        if more:
                            data += ser.read(more)
            except (serial.SerialException, OSError, TypeError, ValueError) as exc:
                if self._stop.is_set():
                    return 'stop'
                self.counters['read_errors'] += 1
                self.last_error = f'{type(exc).__name__}: {exc}'.splitlines()[0][:160]
                return 'error'
            if data:
                self.ingest(data, time.time())
            elif (
                p['replay'] == 'auto'
                and p['replay_file']
                and not self.answered
                and time.monotonic() - opened >= p['answer_timeout_s']
            ):
                return 'silent'
            self._diagnostics_due(time.monotonic())
        return 'stop'

    def ingest(self, data: bytes, t_rx: float) -> None:
        """Bytes received at host time ``t_rx`` (s): capture, parse, publish. Never raises."""
        cap = self.capture
        if cap is not None:
            try:
                cap.write(data, t_rx)
            except (OSError, ValueError) as exc:
                self.last_error = f'capture: {exc}'
                self._close_capture()
        records = self.parser.feed(data, t_rx)
        if records:
            self.answered = True
            bus = self.pubs.bus
            try:
                if bus is None:
                    self.on_records(records)
                else:  # in-process subscribers take the read's records as one hand-over
                    with bus.group():
                        self.on_records(records)
            except Exception as exc:  # noqa: BLE001 - a bad record must not stop the driver
                self.counters['handler_errors'] += 1
                self.last_error = f'handler: {type(exc).__name__}: {exc}'[:160]

    # ---------------------------------------------------------------- replay
    def _replay(self) -> None:
        p = self.p
        path = p['replay_file']
        self.counters['replays'] += 1
        self.mode = 'replay'
        if not self.reason or self.reason.startswith(('cannot open', 'reading')):
            self.reason = (
                f'port {p["port"] or "(none)"} ' f'{"absent" if self.counters["open_failures"] else "silent"}'
            )
        self.reason = f'replaying {path} ({self.reason})'
        self.get_logger().info(self.reason)
        self.parser.flush()
        self.reset()
        try:
            if is_capture(path):
                self._replay_capture(path)
            else:
                self._replay_bag(path)
        except _Stopped:
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged file must not kill the driver
            self.last_error = f'replay: {type(exc).__name__}: {exc}'.splitlines()[0][:160]
            self.get_logger().error(self.last_error)
        self.parser.flush()
        self.reset()

    def _replay_capture(self, path: str) -> None:
        """One pass of a raw capture through the parser, with its receive times (shifted to
        now with ``replay_time`` now). Looping is ``_loop``'s: each pass re-decides."""
        now_mode = self.p['replay_time'] == 'now'
        shift = None
        for t_rx, data in capture_replay(
            path, self.p['replay_rate'], sleep=self._sleep, stopped=self._stop.is_set
        ):
            if now_mode:
                if shift is None:
                    shift = time.time() - t_rx
                t_rx += shift
            self.ingest(data, t_rx)
            self.counters['replayed_messages'] += 1
            self._diagnostics_due(time.monotonic())
        if self._stop.is_set():
            raise _Stopped

    def _replay_bag(self, path: str) -> None:
        """One pass of the driver's own topics of a recording, republished as recorded (their
        stamps shifted to now with ``replay_time`` now)."""
        now_mode = self.p['replay_time'] == 'now'
        shift = None
        for topic, _msgtype, log_ns, data in bag_replay(
            path, self.own_topics(), self.p['replay_rate'], sleep=self._sleep, stopped=self._stop.is_set
        ):
            if shift is None:
                shift = time.time_ns() - log_ns if now_mode else 0
            if shift:
                data = shift_stamp(data, shift)
            self.pubs.publish_raw(topic, data)
            self.counters['replayed_messages'] += 1
            self._diagnostics_due(time.monotonic())
        if self._stop.is_set():
            raise _Stopped

    # ---------------------------------------------------------------- diagnostics
    def status_values(self) -> dict[str, object]:
        """Extra diagnostic key/values of the subclass."""
        return {}

    @background
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        c = self.parser.counters
        frames = c.get('frames_ok', 0)
        dt = max(1e-6, now - self._diag_prev)
        rate = (frames - self._frames_prev) / dt
        self._frames_prev, self._diag_prev = frames, now
        p = self.p
        if self.mode == 'live' and rate > 0:
            level, msg = 'ok', f'live on {p["port"]}: {rate:.1f} frames/s'
        elif self.mode in ('replay', 'replay finished'):
            level, msg = 'warn', self.reason
        elif self.mode == 'live':
            level, msg = 'warn', f'{p["port"]} open but no valid frame for {dt:.1f} s'
        else:
            level, msg = 'error', f'{self.mode}: {self.reason}'
        values = {
            'mode': self.mode,
            'port': p['port'],
            'baud': p['baud'],
            'frame_rate_hz': rate,
            'reason': self.reason,
            'last_error': self.last_error,
            'replay_file': p['replay_file'],
            'capture_file': self.capture_path,
        }
        # copies first (one C call each): the read thread may add a key meanwhile
        values.update(dict(self.counters))
        values.update(dict(c))
        for k, n in dict(getattr(self.parser, 'rejected_fields', {})).items():
            values[f'out_of_range {k}'] = n
        for topic, n in dict(self.pubs.counts).items():
            values[f'published {topic}'] = n
        values.update(self.status_values())
        try:
            self.diag.publish(
                [(f'{self.get_name()}: {self.DRIVER}', level, msg, p['port'] or p['replay_file'], values)]
            )
        except Exception:  # noqa: BLE001 - context going down
            pass


def shift_stamp(payload: bytes, shift_ns: int) -> bytes:
    """The CDR payload with its first time field (header.stamp) moved by ``shift_ns``."""
    t = raw_stamp_ns(payload)
    if t is None:
        return payload
    sec, nsec = divmod(t + shift_ns, NS)
    fmt = '<iI' if payload[1] & 1 else '>iI'
    b = bytearray(payload)
    struct.pack_into(fmt, b, 4, sec, nsec)
    return bytes(b)


def contract_type(topic: str) -> str:
    spec = topic_spec(topic)
    if spec is None:
        raise ValueError(f'{topic}: not a contract topic')
    return spec.msgtype
