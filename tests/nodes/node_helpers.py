"""Helpers of the node-graph tests: pseudo-terminal devices, a collecting subscriber, waits."""

from __future__ import annotations

import os
import threading
import time
import tty
from pathlib import Path

import numpy as np
from rclpy.node import Node

from msgs_adapters import cdr
from msgs_adapters.ros import drain, msg_class, subscriber_qos


class PtyDevice:
    """A fake serial device: a pty whose slave is reachable at the stable path ``link``
    (a symlink, like udev's /dev/serial/by-id); ``vanish()`` and ``appear()`` unplug and
    replug it (a new pty behind the same path)."""

    def __init__(self, directory, name='tty0'):
        self.link = Path(directory) / name
        self.master = self.slave = None
        self.appear()

    def appear(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tmp = self.link.with_suffix('.new')
        if tmp.exists() or tmp.is_symlink():
            tmp.unlink()
        os.symlink(os.ttyname(self.slave), tmp)
        os.replace(tmp, self.link)

    def write(self, data: bytes):
        view = memoryview(data)
        while view:
            n = os.write(self.master, view)
            view = view[n:]

    def vanish(self):
        if self.link.is_symlink():
            self.link.unlink()
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None

    def close(self):
        self.vanish()


class Collector(Node):
    """Subscribes raw (RELIABLE KEEP_ALL) to ``topics`` and keeps every payload."""

    def __init__(self, context, topics: dict, name='collector', best_effort=()):
        super().__init__(name, context=context, start_parameter_services=False)
        self.msgs = {t: [] for t in topics}
        self.types = dict(topics)
        self.lock = threading.Lock()
        self.subs = {}
        for t, ty in topics.items():
            qos = subscriber_qos(True, depth=100, best_effort=t in best_effort)
            self.subs[t] = self.create_subscription(msg_class(ty), t, self._cb(t), qos, raw=True)

    def _cb(self, topic):
        def cb(raw):
            got = drain(self.subs[topic], raw)
            with self.lock:
                self.msgs[topic].extend(got)

        return cb

    def count(self, topic):
        with self.lock:
            return len(self.msgs[topic])

    def columns(self, topic):
        with self.lock:
            raws = list(self.msgs[topic])
        return cdr.decode(self.types[topic], raws)


def wait_until(pred, timeout=10.0, period=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period)
    return pred()


def wait_matched(pub_node, topic, n=1, timeout=5.0):
    return wait_until(lambda: pub_node.count_subscribers(topic) >= n, timeout)


def stamps(cols):
    return np.asarray(cols['stamp_ns'], np.int64)
