"""How soon a publisher sees a DDS reader that matched (``publishers.MatchedReaders``): within
``start_ttl_s`` in its first ``start_s`` (the start of ``windcomp run``, when the readers of the
processes already up match), within ``ttl_s`` afterwards; a count with readers is kept ``ttl_s``."""

import time

from wind_node.live.publishers import MatchedReaders


class _Pub:
    """A publisher whose matched readers the test sets; counts the graph queries."""

    def __init__(self) -> None:
        self.readers = 0
        self.asked = 0

    def get_subscription_count(self) -> int:
        self.asked += 1
        return self.readers


def _seen_after(m: MatchedReaders, pub: _Pub) -> float:
    """Seconds from a reader's match until ``count`` says so (polled every 2 ms)."""
    m.count('/wind', pub)  # no reader yet: remembered
    pub.readers = 1
    t0 = time.monotonic()
    while m.count('/wind', pub) == 0:
        time.sleep(0.002)
    return time.monotonic() - t0


def test_a_reader_that_matches_at_the_start_is_seen_within_the_short_ttl():
    m = MatchedReaders(ttl_s=0.25, start_ttl_s=0.02, start_s=5.0)
    assert _seen_after(m, _Pub()) < 0.1  # 0.02 s and a loaded host's scheduling


def test_after_the_start_a_reader_is_seen_within_the_long_ttl_and_not_asked_for_each_message():
    m = MatchedReaders(ttl_s=0.25, start_ttl_s=0.02, start_s=0.0)
    pub = _Pub()
    seen = _seen_after(m, pub)
    assert 0.1 < seen < 0.5
    # with a reader, a count is kept ttl_s even at the start (no query a message)
    m2 = MatchedReaders(ttl_s=0.25, start_ttl_s=0.02, start_s=5.0)
    pub2 = _Pub()
    pub2.readers = 1
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.2:
        assert m2.count('/wind', pub2) == 1
        time.sleep(0.002)
    assert pub2.asked == 1
