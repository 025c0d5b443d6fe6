"""The display's in-process path (``DisplayNode._take_local``): raw payloads and Deferred
publications from the bus, counted exactly, the newest shown, every message of a topic that a
Foxglove viewer subscribes to logged in order, and no payload made that nobody needs."""

import rclpy
from display_helpers import make_messages, ncar_table

from msgs_adapters.ros import raw_stamp_ns
from wind_node.live.display.node import DisplayNode
from wind_node.live.local_bus import Deferred, LocalBus

OUTPUTS = ['/wind', '/air_data/flow', '/air_data/static_pressure', '/air_data/dynamic_pressure']


class FakeBridge:
    """A Foxglove bridge whose viewer subscribes to ``wanted``."""

    def __init__(self, wanted):
        self.wanted = set(wanted)
        self.logged = []

    def wants(self, topic):
        return topic in self.wanted

    def log(self, topic, raw, t_ns):
        self.logged.append((topic, raw, t_ns))

    def stop(self):
        pass


def test_counts_newest_and_foxglove_of_a_batch():
    domain_id = 58  # this directory picks its own ids (test_display_graph: 59)
    n = 10
    msgs = make_messages(ncar_table(n))
    by_topic = {}
    for stamp, topic, raw in msgs:
        by_topic.setdefault(topic, []).append((stamp, raw))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    try:
        bus = LocalBus()
        local = OUTPUTS + ['/ins/fix']
        node = DisplayNode(
            'display_local',
            {'web_enable': False, 'iwg1_enable': False, 'foxglove_enable': False},
            context=ctx,
            bus=bus,
            local_topics=local,
        )
        try:
            node.foxglove = FakeBridge(['/air_data/flow'])
            made = []

            def maker(i):
                def make(topics):
                    made.append((i, tuple(topics)))
                    return {t: [by_topic[t][i][1]] for t in topics}

                return make

            # the wind node's outputs as one Deferred a scan (the same plan's topics list, with a
            # topic the display does not take), the fix as raw payloads, as the bus hands them
            plan_topics = OUTPUTS + ['/air_data/velocity']
            for i in range(n):
                counts = dict.fromkeys(plan_topics, 1)
                for tk in bus.deferred_takers('/wind'):
                    tk(Deferred(maker(i), plan_topics, counts))
                for cb in bus._raw_subs['/ins/fix']:
                    cb(by_topic['/ins/fix'][i][1])
            node._take_local()
            counts = node.state.counts()
            for t in local:
                assert counts[t]['received'] == n, (t, counts[t])
            # the newest of each shown topic was decoded: the page shows the last sample
            groups = node.state.snapshot()['groups']
            last_t = by_topic['/wind'][-1][0] / 1e9
            assert abs(groups['wind']['t'] - last_t) < 1e-6
            assert abs(groups['flow']['t'] - last_t) < 1e-6
            assert abs(groups['fix']['t'] - by_topic['/ins/fix'][-1][0] / 1e9) < 1e-6
            # every /air_data/flow message went to the viewer, in order, with its stamp
            want = [(t, raw) for t, raw in by_topic['/air_data/flow']]
            got = [(t_ns, raw) for topic, raw, t_ns in node.foxglove.logged]
            assert got == want
            assert all(t == raw_stamp_ns(raw) for t, raw in got)
            # payloads made: the flow of every scan (viewer), the shown topics of the last scan
            # only, never /air_data/velocity (nobody takes it)
            flat = [(i, t) for i, topics in made for t in topics]
            assert sorted(i for i, t in flat if t == '/air_data/flow') == list(range(n))
            assert {i for i, t in flat if t != '/air_data/flow'} == {n - 1}
            assert not any(t == '/air_data/velocity' for _i, t in flat)
        finally:
            node.foxglove = None
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_iwg1_means_take_every_message_of_the_bus():
    # The in-process path hands the IWG1 means every message (a Deferred a scan, as the wind
    # node's publications come), not only the newest the page decodes: the packet of second S is
    # the one the means test computes by hand, read back as NCAR's reader does.
    import socket

    from test_display_iwg1_means import POS, TOL, S, expected, messages, ncar_read

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(('127.0.0.1', 0))
    rx.settimeout(5.0)
    msgs = messages()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=58)  # no DDS traffic: the bus only
    try:
        bus = LocalBus()
        node = DisplayNode(
            'display_local_iwg1',
            {
                'web_enable': False,
                'foxglove_enable': False,
                'iwg1_port': rx.getsockname()[1],
                'iwg1_rate_hz': 5.0,
            },
            context=ctx,
            bus=bus,
            local_topics=list(msgs),
        )
        try:
            topics = list(msgs)
            n = len(msgs['/wind'])
            for i in range(n):  # one publication a sample index, humidity when it has one
                have = [t for t in topics if i < len(msgs[t])]

                def make(ts, i=i):
                    return {t: [msgs[t][i]] for t in ts}

                for tk in bus.deferred_takers('/wind'):
                    tk(Deferred(make, have, dict.fromkeys(have, 1)))
                if i % 50 == 49:
                    node._take_local()
            node._take_local()
            lines = []  # S-1 may go out first, as soon as it completes
            while not lines or not lines[-1].startswith('IWG1,20261220T152306,'):
                lines.append(rx.recv(4096).decode('ascii'))
                assert len(lines) <= 3, lines
            line = lines[-1]
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        rx.close()
    date, tsec, rec = ncar_read(line)
    assert (date, tsec) == ('20261220', (S % 86400))
    for name, value in expected().items():
        assert abs(rec[name] - value) <= TOL.get(name, 2e-3), (name, rec[name], value)
    assert len(POS) == 31
