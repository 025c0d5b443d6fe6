"""The driver nodes with bad values and bad sample times in one read: the good records of the
read are published, the bad ones dropped or NaN, and every rejection reaches /diagnostics."""

import math

import numpy as np

from wind_node.io.parsers.framing import nmea_wrap
from wind_node.io.parsers.probe_scan import encode_pscan
from wind_node.io.parsers.vectornav import encode_vnins, encode_vnymr
from wind_node.live.drivers.ins_node import InsDriver
from wind_node.live.drivers.probe_node import ProbeDriver
from wind_node.live.graph import Graph

DOMAIN = 61  # a context of its own; nothing is spun or discovered
T0 = 1.7e9


def _diag(drv):
    got = []
    drv.diag.publish = lambda items: got.append(items)
    drv._publish_diagnostics()
    ((name, level, msg, hw, values),) = got[0]
    return values


def _published(drv, topic, sent):
    """What the driver handed its publisher of ``topic``: (stamps, values) from publish_columns."""
    return sent.get(topic, [])


def test_probe_driver_publishes_the_good_scans_of_a_read_with_bad_ones():
    with Graph(DOMAIN) as g:
        drv = g.add(
            ProbeDriver(
                'probe_driver',
                {'port': '', 'replay': 'never', 'diagnostics_period_s': 1e6},
                context=g.context,
            )
        )
        try:
            sent = {}
            pubs = drv.pubs
            orig = pubs.publish_columns

            def capture(topic, cols, **kw):
                if cols is not None:
                    sent.setdefault(topic, []).append(cols)
                return orig(topic, cols, **kw)

            pubs.publish_columns = capture
            pubs.dds_wanted = lambda *t: True  # as if a DDS reader listened: the columns path
            for k in range(100):  # on time, one scan a read: the sample clock's offset is T0 + 2 ms
                drv.ingest(
                    encode_pscan(k, 9.0 + 0.01 * k, 69000.0, 4500.0, 1.0, -1.0, 290.0, 0.5),
                    T0 + 9.0 + 0.01 * k + 0.002,
                )
            sent.clear()
            # then a stalled port: 56 scans in one read, 0.1 s late, the bad sample time among them
            good = [
                encode_pscan(k, 10.0 + 0.01 * k, 70000.0 + k, 4500.0, 1.0, -1.0, 290.0, 0.5)
                for k in range(54)
            ]
            bad_time = nmea_wrap("PSCAN,54,1e25,70000.00,4500.000,1.000,1.000,15.000,0.4500")
            bad_p = encode_pscan(55, 10.55, 70000.0, 4500.0, 1.0, -1.0, 290.0, 0.5).replace(
                b"70000.00", b"-1e30"
            )
            bad_p = nmea_wrap(bad_p[1 : bad_p.index(b"*")])
            drv.ingest(b"".join(good[:27]) + bad_time + b"".join(good[27:]) + bad_p, T0 + 10.65)
            st = np.concatenate([c['stamp_ns'] for c in sent['/probe/static_pressure']])
            p = np.concatenate([c['fluid_pressure'] for c in sent['/probe/static_pressure']])
            assert len(st) == 55  # 54 good scans and the one with a rejected pressure (NaN)
            np.testing.assert_allclose(p[:54], 70000.0 + np.arange(54))
            assert math.isnan(p[54])
            # each at its sample time on the clock of the earlier scans: no jump, no loss
            want = np.r_[10.0 + 0.01 * np.arange(54), 10.55] + 0.002
            np.testing.assert_allclose(st / 1e9 - T0, want, atol=2e-6)
            v = _diag(drv)
            assert v['bad_sample_time'] == 1 and v['out_of_range'] == 1 and v['out_of_range p_si'] == 1
            assert v['handler_errors'] == 0 and v['clock_jumps'] == 0
        finally:
            drv.stop()


def test_ins_driver_counts_out_of_range_values_and_a_rejected_week():
    with Graph(DOMAIN + 1) as g:
        drv = g.add(
            InsDriver(
                'ins_driver', {'port': '', 'replay': 'never', 'diagnostics_period_s': 1e6}, context=g.context
            )
        )
        try:
            ok = encode_vnins(1000.0, 2300, 2, 0.1, 0.02, -0.03, 45.0, 7.0, 1000.0, 50.0, -2.0, 0.5)
            week = encode_vnins(1000.01, 2300, 2, 0.1, 0.02, -0.03, 45.0, 7.0, 1000.0, 50.0, -2.0, 0.5)
            week = nmea_wrap(week[1 : week.index(b"*")].replace(b",2300,", b",-7,"))
            lat = encode_vnins(1000.02, 2300, 2, 0.1, 0.02, -0.03, 45.0, 7.0, 1000.0, 50.0, -2.0, 0.5)
            lat = nmea_wrap(lat[1 : lat.index(b"*")].replace(b"+45.00000000", b"+999.00000000"))
            ymr = encode_vnymr(0.1, 0.02, -0.03, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8, 0.0, 0.0, 0.0)
            drv.ingest(ok + ymr, T0)
            drv.ingest(week + ymr, T0 + 0.01)
            drv.ingest(lat + ymr, T0 + 0.02)
            v = _diag(drv)
            assert v['out_of_range'] == 2 and v['out_of_range week'] == 1 and v['out_of_range lat'] == 1
            assert v['frames_ok'] == 5 and v['handler_errors'] == 0
            assert drv.pubs.counts['/ins/fix'] == 2  # the frame with the bad week is not published
        finally:
            drv.stop()
