"""The live node graph (rclpy): thin nodes around the plain-Python parts of windcomp.

- ``graph``: ``Graph`` (one context, one SingleThreadedExecutor, its spin thread) and ``Ticker``;
  ``params`` (node parameters), ``publishers`` (raw publishers), ``diagnostics``; ``common``
  re-exports them for older imports;
- ``replay``: the one replay (bag or capture, paced on a clock) of the player and the drivers;
- ``serial_driver``: base of the driver nodes in ``wind_node.io.parsers.*_node`` (port, back-off,
  raw capture, replay fallback);
- ``wind``: the wind node; ``recorder`` (``windcomp record``); ``player`` (``windcomp play``);
- ``devices``: simulated serial devices on pseudo-terminals; ``run`` (``windcomp run``).
"""
