"""Old home of the graph's plumbing, kept for the imports of tests, tools and ``wind.py``: the
parts live in ``graph`` (Graph, Ticker, stop signals), ``params`` (declaring and coercing node
parameters), ``publishers`` (RawPublishers, MatchedReaders) and ``diagnostics``."""
from __future__ import annotations

from .diagnostics import Diagnostics
from .graph import Graph, Ticker, install_stop_handlers
from .params import declare_parameters, node_kwargs
from .publishers import Listeners, MatchedReaders, RawPublishers, quiet_publisher_events

__all__ = ['Diagnostics', 'Graph', 'Listeners', 'MatchedReaders', 'RawPublishers', 'Ticker',
           'declare_parameters', 'install_stop_handlers', 'node_kwargs', 'quiet_publisher_events']
