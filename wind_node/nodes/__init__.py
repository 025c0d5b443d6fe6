"""The live node graph (rclpy): thin nodes around the plain-Python parts of windcomp.

- ``common``: ``Graph`` (one context, one SingleThreadedExecutor, its spin thread), parameters,
  raw publishers, /diagnostics;
- ``serial_driver``: base of the driver nodes in ``wind_node.drivers.*_node`` (port, back-off,
  raw capture, replay fallback);
- ``wind``: the wind node; ``recorder`` (``windcomp record``); ``player`` (``windcomp play``);
- ``devices``: simulated serial devices on pseudo-terminals; ``run`` (``windcomp run``).
"""
