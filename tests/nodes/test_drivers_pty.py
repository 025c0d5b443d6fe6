"""Driver nodes on pseudo-terminals: clean streams, garbage, bad checksums, split frames, a port that
vanishes and returns, sample-clock stamping, raw capture and replay fallback, /diagnostics.

The reference is always what the fake device wrote (encoded here with the format's encoder, an
independent path from the node's decode -> ROS message -> decode chain)."""

import math
import random
import time

import numpy as np
from node_helpers import Collector, PtyDevice, stamps, wait_until

from msgs_adapters.convert import columns_to_streams
from wind_node.io.parsers.aimms import encode_met, encode_state
from wind_node.io.parsers.capture import parse_capture
from wind_node.io.parsers.nmea import encode_gga, encode_pashr, encode_vtg
from wind_node.io.parsers.probe_scan import ProbeScanParser, encode_pscan
from wind_node.io.parsers.vectornav import encode_vnins, encode_vnymr
from wind_node.live.drivers.aimms_node import AimmsDriver
from wind_node.live.drivers.ins_node import InsDriver
from wind_node.live.drivers.probe_node import ProbeDriver
from wind_node.live.graph import Graph

FP = 'sensor_msgs/msg/FluidPressure'
DIAG = 'diagnostic_msgs/msg/DiagnosticArray'
PROBE_TOPICS = {
    '/probe/static_pressure': FP,
    '/probe/dynamic_pressure': FP,
    '/probe/alpha_pressure': FP,
    '/probe/beta_pressure': FP,
    '/air/total_temperature': 'sensor_msgs/msg/Temperature',
    '/diagnostics': DIAG,
}
FAST = {'read_timeout_s': 0.05, 'reconnect_min_s': 0.05, 'reconnect_max_s': 0.2, 'diagnostics_period_s': 0.2}


def scan(k, t0=100.0):
    """Scan k of a synthetic stream: values that identify k."""
    return encode_pscan(
        k, t0 + 0.01 * k, 80000.0 + k, 2000.0 + 0.5 * k, 10.0 + k, -5.0 - k, 290.0 + 0.01 * k, 0.5
    )


def garbage(rng, n):
    """Line noise without frame starts or line ends (so every frame around it stays whole)."""
    return bytes(b for b in rng.randbytes(n * 2) if b not in b'$\n\r')[:n]


def corrupt(frame: bytes) -> bytes:
    b = bytearray(frame)
    i = b.index(b',') + 2  # a digit of the body: the checksum no longer matches
    b[i] = ord('7') if b[i] != ord('7') else ord('3')
    return bytes(b)


def write_chunked(dev, data, rng, max_chunk=25):
    i = 0
    while i < len(data):
        n = rng.randint(1, max_chunk)
        dev.write(data[i : i + n])
        i += n
        if rng.random() < 0.3:
            time.sleep(0.001)


def diag_values(col, name_part):
    """key -> value of the newest /diagnostics status whose name contains ``name_part``."""
    for arr in reversed(col.columns('/diagnostics')['message']):
        for st in arr.status:
            if name_part in st.name:
                return st, {kv.key: kv.value for kv in st.values}
    return None, {}


def test_probe_clean_garbage_checksums_and_split_frames(tmp_path, domain_id):
    rng = random.Random(7)
    dev = PtyDevice(tmp_path, 'probe')
    n, bad = 120, {5, 17, 18, 60, 99}
    stream, garbage_bytes = bytearray(), 0
    for k in range(n):
        frame = scan(k)
        stream += corrupt(frame) if k in bad else frame
        if k % 7 == 3:
            g = garbage(rng, rng.randint(1, 40))
            garbage_bytes += len(g)
            stream += g
    stream += b'$PSCAN,99,1.0,7'  # a frame cut off by a reset, then the stream goes on
    tail = scan(n)
    stream += b'\r\n' + tail  # the fragment's line ends: a checksum error, then one more scan
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                ProbeDriver('probe_driver', dict(FAST, port=str(dev.link), replay='never'), context=g.context)
            )
            col = g.add(Collector(g.context, PROBE_TOPICS))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            write_chunked(dev, bytes(stream), rng)
            want = n - len(bad) + 1
            assert wait_until(lambda: col.count('/probe/beta_pressure') >= want, 10)
            time.sleep(0.3)
            c = drv.parser.counters
            assert c['frames_ok'] == want
            assert c['checksum_errors'] == len(bad) + 1
            assert c['resync_bytes'] >= garbage_bytes
            static = col.columns('/probe/static_pressure')
            good = [k for k in range(n) if k not in bad] + [n]
            np.testing.assert_allclose(static['fluid_pressure'], [80000.0 + k for k in good])
            beta = col.columns('/probe/beta_pressure')
            np.testing.assert_allclose(beta['fluid_pressure'], [-5.0 - k for k in good])
            # the four ports of a scan carry one identical stamp
            for t in ('/probe/dynamic_pressure', '/probe/alpha_pressure', '/probe/beta_pressure'):
                np.testing.assert_array_equal(stamps(col.columns(t)), stamps(static))
            temp = col.columns('/air/total_temperature')['temperature']
            np.testing.assert_allclose(temp, [290.0 + 0.01 * k - 273.15 for k in good], atol=6e-4)
            assert wait_until(
                lambda: diag_values(col, 'probe_driver')[1].get('checksum_errors') == str(len(bad) + 1), 3
            )
            st, vals = diag_values(col, 'probe_driver')
            assert vals['frames_ok'] == str(want) and vals['mode'] == 'live'
    finally:
        dev.close()


def test_port_vanishes_and_returns(tmp_path, domain_id):
    dev = PtyDevice(tmp_path, 'probe')
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                ProbeDriver('probe_driver', dict(FAST, port=str(dev.link), replay='never'), context=g.context)
            )
            col = g.add(Collector(g.context, PROBE_TOPICS))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            for k in range(20):
                dev.write(scan(k))
                time.sleep(0.005)
            assert wait_until(lambda: col.count('/probe/static_pressure') == 20, 5)
            dev.vanish()  # unplugged: reads fail, then the path is gone
            assert wait_until(
                lambda: drv.counters['reconnects'] >= 1 and drv.counters['open_failures'] >= 1, 5
            ), drv.counters
            assert drv.mode in ('port absent', 'reconnecting')
            time.sleep(0.3)
            dev.appear()  # plugged back: a new pty behind the same path
            assert wait_until(lambda: drv.mode == 'live', 5), drv.mode
            time.sleep(0.1)
            for k in range(20, 40):
                dev.write(scan(k))
                time.sleep(0.005)
            assert wait_until(lambda: col.count('/probe/static_pressure') == 40, 5)
            p = col.columns('/probe/static_pressure')['fluid_pressure']
            np.testing.assert_allclose(p, 80000.0 + np.arange(40))
            assert wait_until(lambda: int(diag_values(col, 'probe_driver')[1].get('reconnects', 0)) >= 1, 3)
    finally:
        dev.close()


def test_stamps_follow_the_sample_clock_not_the_arrival(tmp_path, domain_id):
    rng = random.Random(3)
    dev = PtyDevice(tmp_path, 'probe')
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                ProbeDriver('probe_driver', dict(FAST, port=str(dev.link), replay='never'), context=g.context)
            )
            col = g.add(Collector(g.context, PROBE_TOPICS))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            t0 = time.monotonic()
            arrivals = []
            for k in range(150):
                # device samples every 10 ms; the frame leaves 0-6 ms later (buffering, load)
                due = t0 + 0.01 * k + rng.uniform(0.0, 0.006)
                time.sleep(max(0.0, due - time.monotonic()))
                arrivals.append(time.monotonic())
                dev.write(scan(k))
            assert wait_until(lambda: col.count('/probe/static_pressure') == 150, 5)
            s = stamps(col.columns('/probe/static_pressure')) / 1e9
            jitter_arrival = np.std(np.diff(arrivals))
            d = np.diff(s)[20:]  # after the running minimum has seen a quick arrival
            assert jitter_arrival > 1e-3
            dev_ = np.abs(d - 0.01)
            # the stamp steps only when a quicker arrival lowers the offset estimate: rarely, and
            # by what the running minimum of the first 20 delays (0-6 ms each, plus the host's)
            # had left (0.6 ms seen on a loaded host), never by the arrival jitter itself
            assert np.median(dev_) < 5e-6 and np.max(dev_) < 1.5e-3, (np.median(dev_), dev_.max())
            assert np.count_nonzero(dev_ > 5e-6) <= 10, np.count_nonzero(dev_ > 5e-6)
            assert np.std(d) < 0.1 * jitter_arrival
            # stamped at the sample time in host time: never after the frame's arrival
            assert drv.clock.counters['clock_jumps'] == 0
    finally:
        dev.close()


def test_capture_then_replay_fallback_from_capture(tmp_path, domain_id):
    rng = random.Random(11)
    dev = PtyDevice(tmp_path, 'probe')
    cap_dir = tmp_path / 'captures'
    data = bytearray()
    for k in range(60):
        data += scan(k)
        if k % 10 == 0:
            data += garbage(rng, 15)
    data += corrupt(scan(60))
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                ProbeDriver(
                    'probe_driver',
                    dict(FAST, port=str(dev.link), replay='never', capture_dir=str(cap_dir)),
                    context=g.context,
                )
            )
            col = g.add(Collector(g.context, PROBE_TOPICS))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            for k in range(0, len(data), 90):
                dev.write(bytes(data[k : k + 90]))
                time.sleep(0.01)
            assert wait_until(lambda: col.count('/probe/static_pressure') == 60, 5)
            live = col.columns('/probe/static_pressure')
    finally:
        dev.close()
    files = sorted(cap_dir.glob('*.wcap'))
    assert len(files) == 1
    recs, reader = parse_capture(files[0], parser := ProbeScanParser())
    assert reader.meta['port'] == str(dev.link)
    assert len(recs) == 60 and parser.counters['checksum_errors'] == 1
    assert sum(len(d) for _, d in reader) == len(data)  # every byte received
    # the port is absent: after answer_timeout_s the driver replays the capture instead
    with Graph(domain_id) as g:
        drv = g.add(
            ProbeDriver(
                'probe_driver',
                dict(
                    FAST,
                    port=str(tmp_path / 'nothing'),
                    replay='auto',
                    replay_file=str(files[0]),
                    answer_timeout_s=0.3,
                    replay_rate=5.0,
                ),
                context=g.context,
            )
        )
        col = g.add(Collector(g.context, PROBE_TOPICS))
        g.start()
        assert wait_until(lambda: col.count('/probe/static_pressure') == 60, 10)
        replayed = col.columns('/probe/static_pressure')
        assert drv.counters['replays'] == 1 and drv.counters['open_failures'] >= 1
        st, vals = diag_values(col, 'probe_driver')
        assert wait_until(lambda: 'replaying' in (diag_values(col, 'probe_driver')[0] or st).message, 3)
        # the corrupted scan is the capture's last bytes: fed a moment after the 60th good one
        assert wait_until(lambda: drv.parser.counters['checksum_errors'] == 1, 3), drv.parser.counters
    np.testing.assert_array_equal(replayed['fluid_pressure'], live['fluid_pressure'])
    # same bytes, same receive times, same sample clock: the same stamps
    np.testing.assert_array_equal(stamps(replayed), stamps(live))


def test_replay_fallback_from_a_recording(tmp_path, domain_id):
    from wind_node.analysis.sim import get_scenario, simulate
    from wind_node.analysis.sim.recording import write_simulation
    from wind_node.io.bag import read_bag

    res = simulate(get_scenario('level', seed=1, duration_scale=0.02))
    write_simulation(res, str(tmp_path / 'flight'))
    bag = tmp_path / 'flight' / 'recording'
    ref = read_bag(bag, ['/probe/static_pressure', '/air/total_temperature'])
    with Graph(domain_id) as g:
        drv = g.add(
            ProbeDriver(
                'probe_driver',
                dict(FAST, port='', replay='always', replay_file=str(bag), replay_rate=0.0),
                context=g.context,
            )
        )
        col = g.add(Collector(g.context, PROBE_TOPICS))
        g.start()
        n = len(ref['/probe/static_pressure']['stamp_ns'])
        assert wait_until(lambda: col.count('/probe/static_pressure') == n, 20)
        assert wait_until(
            lambda: col.count('/air/total_temperature') == len(ref['/air/total_temperature']['stamp_ns']), 5
        )
        got = col.columns('/probe/static_pressure')
        np.testing.assert_array_equal(stamps(got), ref['/probe/static_pressure']['stamp_ns'])
        np.testing.assert_array_equal(got['fluid_pressure'], ref['/probe/static_pressure']['fluid_pressure'])
        assert wait_until(lambda: drv.mode == 'replay finished', 5)
        assert wait_until(lambda: 'replay' in diag_values(col, 'probe_driver')[1].get('mode', ''), 3)


def test_a_looped_replay_of_nothing_does_not_spin(tmp_path, domain_id):
    """replay_loop over a capture with no frame (or a file that fails): the driver waits between
    passes with the reconnect back-off and says why, instead of looping at once (a core spun)."""
    empty = tmp_path / 'empty.wcap'
    empty.write_bytes(b'')
    with Graph(domain_id) as g:
        drv = g.add(
            ProbeDriver(
                'probe_driver',
                dict(FAST, port='', replay='always', replay_file=str(empty), replay_loop=True),
                context=g.context,
            )
        )
        g.start()
        time.sleep(2.0)
        passes = drv.counters['replays']
        assert 'gave nothing' in drv.reason, drv.reason
    # back-off 0.05 s doubling to 0.2 s: about 12 passes in 2 s (tens of thousands before)
    assert 2 <= passes <= 20, passes


def test_aimms_driver(tmp_path, domain_id):
    rng = random.Random(5)
    dev = PtyDevice(tmp_path, 'aimms')
    topics = {
        '/aimms/wind': 'geometry_msgs/msg/TwistWithCovarianceStamped',
        '/aimms/air_temperature': 'sensor_msgs/msg/Temperature',
        '/aimms/flow': 'geometry_msgs/msg/Vector3Stamped',
        '/diagnostics': DIAG,
    }
    frames, want = [], []
    for k in range(40):
        wn, we = 3.0 + 0.01 * k, -4.0 - 0.02 * k
        f = encode_met(43200.0 + k // 20, 268.15 + 0.01 * k, 0.45, 85000.0, wn, we)
        if k == 13:
            f = f[:-2] + bytes([f[-2] ^ 0xFF, f[-1]])  # bad checksum
        else:
            want.append((we, wn, 268.15 + 0.01 * k))
        frames.append(f)
        if k % 5 == 0:
            frames.append(rng.randbytes(rng.randint(1, 30)).replace(b'\x01', b'\x02'))
            frames.append(encode_state(43200.0, tas=70.0, sideslip=math.radians(1.5), w_wind=0.4))
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                AimmsDriver(
                    'aimms_driver',
                    dict(FAST, port=str(dev.link), replay='never', baud=19200),
                    context=g.context,
                )
            )
            col = g.add(Collector(g.context, topics))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            write_chunked(dev, b''.join(frames), rng, max_chunk=11)
            # every topic a met packet feeds (they arrive one after another, not at once)
            for topic in ('/aimms/wind', '/aimms/air_temperature'):
                assert wait_until(lambda topic=topic: col.count(topic) == 39, 5), topic
            assert wait_until(lambda: col.count('/aimms/flow') == 8, 5)
            w = col.columns('/aimms/wind')
            np.testing.assert_allclose(w['twist.twist.linear.x'], [x[0] for x in want], atol=5e-3)
            np.testing.assert_allclose(w['twist.twist.linear.y'], [x[1] for x in want], atol=5e-3)
            # vertical wind from the state packet of the same second (none before the first)
            z = w['twist.twist.linear.z']
            assert np.isnan(z[0])
            np.testing.assert_allclose(z[1:], 0.4, atol=5e-3)
            t = col.columns('/aimms/air_temperature')['temperature']
            np.testing.assert_allclose(t, [x[2] - 273.15 for x in want], atol=6e-3)
            f = col.columns('/aimms/flow')
            np.testing.assert_allclose(f['vector.x'], 70.0)
            np.testing.assert_allclose(f['vector.z'], math.radians(1.5), atol=1e-6)
            assert np.isnan(f['vector.y']).all()  # angle of attack is not in the packet
            assert drv.parser.counters['checksum_errors'] >= 1
            assert drv.parser.counters['frames_ok'] == 39 + 8
    finally:
        dev.close()


def test_ins_driver_vectornav(tmp_path, domain_id):
    dev = PtyDevice(tmp_path, 'ins')
    topics = {
        '/ins/imu': 'sensor_msgs/msg/Imu',
        '/ins/velocity': 'geometry_msgs/msg/TwistWithCovarianceStamped',
        '/ins/fix': 'sensor_msgs/msg/NavSatFix',
    }
    n = 50
    roll = np.radians(np.linspace(-20, 25, n))
    pitch = np.radians(np.linspace(-5, 8, n))
    yaw = np.radians(np.linspace(350, 370, n)) % (2 * np.pi)  # through north
    rates = (0.01, -0.02, 0.05)
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                InsDriver('ins_driver', dict(FAST, port=str(dev.link), replay='never'), context=g.context)
            )
            col = g.add(Collector(g.context, topics))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            for k in range(n):
                tow = 200000.0 + 0.01 * k
                dev.write(
                    encode_vnins(
                        tow,
                        2400,
                        2,
                        yaw[k],
                        pitch[k],
                        roll[k],
                        48.1,
                        11.3,
                        600.0 + k,
                        60.0,
                        -3.0 + 0.01 * k,
                        0.5,
                    )
                    + encode_vnymr(yaw[k], pitch[k], roll[k], 0, 0, 0, 0.1, -0.2, -9.8, *rates)
                )
                time.sleep(0.01)
            assert wait_until(lambda: all(col.count(t) == n for t in topics), 5)
            imu, vel = col.columns('/ins/imu'), col.columns('/ins/velocity')
            np.testing.assert_array_equal(stamps(imu), stamps(vel))  # one sample, one stamp
            d = np.diff(stamps(imu)) / 1e9
            assert np.max(np.abs(d[10:] - 0.01)) < 2e-4
            st = columns_to_streams({'/ins/imu': imu, '/ins/velocity': vel})
            a = st['attitude']
            np.testing.assert_allclose(a['roll'], roll, atol=2e-5)
            np.testing.assert_allclose(a['pitch'], pitch, atol=2e-5)
            dh = (a['heading'] - yaw + np.pi) % (2 * np.pi) - np.pi
            assert np.max(np.abs(dh)) < 2e-5
            np.testing.assert_allclose(a['p'], rates[0], atol=1e-6)
            np.testing.assert_allclose(a['r'], rates[2], atol=1e-6)
            np.testing.assert_allclose(a['a_z'], -9.8, atol=1e-3)
            v = st['velocity']
            np.testing.assert_allclose(v['v_n'], 60.0, atol=1e-3)
            np.testing.assert_allclose(v['v_e'], -3.0 + 0.01 * np.arange(n), atol=1e-3)
            np.testing.assert_allclose(v['v_d'], 0.5, atol=1e-3)
            fix = col.columns('/ins/fix')
            np.testing.assert_allclose(fix['altitude'], 600.0 + np.arange(n), atol=1e-3)
            assert drv.extra['imu_unpaired'] == 0
    finally:
        dev.close()


def test_ins_driver_nmea(tmp_path, domain_id):
    dev = PtyDevice(tmp_path, 'gnss')
    topics = {
        '/ins/imu': 'sensor_msgs/msg/Imu',
        '/ins/velocity': 'geometry_msgs/msg/TwistWithCovarianceStamped',
        '/ins/fix': 'sensor_msgs/msg/NavSatFix',
    }
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                InsDriver(
                    'ins_driver',
                    dict(FAST, port=str(dev.link), replay='never', format='nmea'),
                    context=g.context,
                )
            )
            col = g.add(Collector(g.context, topics))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            for k in range(20):
                t = 3600.0 + 0.1 * k
                dev.write(
                    encode_gga(t, 48.0 + 1e-5 * k, -11.5, 1000.0, undulation=47.0)
                    + encode_vtg(math.radians(30.0), 50.0)
                    + encode_pashr(t, math.radians(90.0 + 0.3 * k), math.radians(5.0), math.radians(-2.0))
                )
                time.sleep(0.02)
            assert wait_until(
                lambda: col.count('/ins/fix') == 20
                and col.count('/ins/imu') == 20
                and col.count('/ins/velocity') == 20,
                5,
            )
            fix = col.columns('/ins/fix')
            np.testing.assert_allclose(fix['altitude'], 1000.0, atol=1e-3)  # ellipsoidal
            np.testing.assert_allclose(fix['latitude'], 48.0 + 1e-5 * np.arange(20), atol=1e-8)
            vel = col.columns('/ins/velocity')
            st = columns_to_streams({'/ins/velocity': vel, '/ins/imu': col.columns('/ins/imu')})
            np.testing.assert_allclose(st['velocity']['v_n'], 50 * math.cos(math.radians(30)), atol=1e-3)
            np.testing.assert_allclose(st['velocity']['v_e'], 50 * math.sin(math.radians(30)), atol=1e-3)
            assert (vel['twist.covariance'][:, 14] == -1).all()  # vertical unknown
            a = st['attitude']
            np.testing.assert_allclose(a['heading'], np.radians(90.0 + 0.3 * np.arange(20)), atol=1e-6)
            np.testing.assert_allclose(a['roll'], math.radians(5.0), atol=1e-6)
            imu = col.columns('/ins/imu')
            # PASHR has no rates: those of its attitude series (a turn of 3 deg/s at roll 5,
            # pitch -2 deg), the first two unknown; the acceleration unknown throughout
            assert list(np.flatnonzero(imu['angular_velocity_covariance'][:, 0] == -1)) == [0, 1]
            assert (imu['linear_acceleration_covariance'][:, 0] == -1).all()
            # over the sentences' own 0.1-s steps (this feed runs 5x faster than that clock:
            # the host's stamps would make them 5x too large)
            yaw_rate = math.radians(3.0)
            pitch, roll = math.radians(-2.0), math.radians(5.0)
            np.testing.assert_allclose(a['r'][2:], yaw_rate * math.cos(pitch) * math.cos(roll), atol=1e-4)
            np.testing.assert_allclose(a['q'][2:], yaw_rate * math.cos(pitch) * math.sin(roll), atol=1e-4)
            np.testing.assert_allclose(a['p'][2:], -yaw_rate * math.sin(pitch), atol=1e-4)
            assert drv.extra['rates_from_attitude'] == 18 and drv.extra['rates_unknown'] == 2
            # VTG has no time: it takes the stamp of the GGA just before it
            np.testing.assert_array_equal(stamps(vel), stamps(fix))
    finally:
        dev.close()


def test_driver_survives_garbage_floods(tmp_path, domain_id):
    rng = random.Random(99)
    dev = PtyDevice(tmp_path, 'probe')
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                ProbeDriver('probe_driver', dict(FAST, port=str(dev.link), replay='never'), context=g.context)
            )
            col = g.add(Collector(g.context, PROBE_TOPICS))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            for k in range(30):
                # anything at all, '$', CR, LF and NUL included, then a good frame
                noise = rng.randbytes(rng.randint(0, 3000))
                dev.write(noise + b'\r\n' + scan(k))
                time.sleep(0.003)
            nan_scan = b'$' + b'PSCAN,30,100.3,nan,inf,-inf,1e308,,,'
            from wind_node.io.parsers.framing import nmea_wrap

            dev.write(nmea_wrap(nan_scan[1:]) + scan(31))
            assert wait_until(lambda: col.count('/probe/static_pressure') >= 31, 10)
            assert drv._thread.is_alive() and drv.mode == 'live'
            p = col.columns('/probe/static_pressure')['fluid_pressure']
            good = [x for x in p if np.isfinite(x)]
            assert set(80000.0 + np.arange(30)).issubset(set(good)) and 80031.0 in good
            assert drv.counters['handler_errors'] == 0
    finally:
        dev.close()


def test_silent_port_falls_back_to_replay(tmp_path, domain_id):
    """The port opens but never gives a valid frame (wrong baud: only noise): after
    answer_timeout_s the driver replays its replay_file and says so."""
    rng = random.Random(1)
    cap = tmp_path / 'cap.wcap'
    from wind_node.io.parsers.capture import CaptureWriter

    with CaptureWriter(cap, meta={'source': 'test'}) as w:
        for k in range(30):
            w.write(scan(k), 1000.0 + 0.01 * k)
    dev = PtyDevice(tmp_path, 'probe')
    try:
        with Graph(domain_id) as g:
            drv = g.add(
                ProbeDriver(
                    'probe_driver',
                    dict(
                        FAST,
                        port=str(dev.link),
                        replay='auto',
                        replay_file=str(cap),
                        replay_rate=0.0,
                        answer_timeout_s=0.5,
                    ),
                    context=g.context,
                )
            )
            col = g.add(Collector(g.context, PROBE_TOPICS))
            g.start()
            assert wait_until(lambda: drv.mode == 'live', 5)
            t0 = time.monotonic()
            while time.monotonic() - t0 < 0.8:
                dev.write(garbage(rng, 50))
                time.sleep(0.02)
            assert wait_until(lambda: col.count('/probe/static_pressure') == 30, 5)
            assert drv.counters['replays'] == 1 and drv.parser.counters['resync_bytes'] > 0
            assert wait_until(lambda: 'silent' in drv.reason or 'replay' in drv.reason, 2)
            st, vals = diag_values(col, 'probe_driver')
            assert wait_until(lambda: 'silent' in (diag_values(col, 'probe_driver')[0] or st).message, 3)
    finally:
        dev.close()
