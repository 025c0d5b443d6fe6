"""A WebSocket front for the foxglove-sdk server: what foxglove_bridge sends that the SDK cannot.

foxglove-sdk 0.30's Python server has no way to add ``serverInfo`` metadata (foxglove_bridge sends
``{"ROS_DISTRO": "jazzy"}``, which viewers use to pick the ROS 2 message profile), and it drops a
client that closes without answering its close frame (RFC 6455 section 5.5.1 asks for one). The
front listens on the display's public address and relays each connection, byte for byte, to the
SDK's server on an ephemeral loopback port, except:

- the first text frame from the server (``serverInfo``) gets the metadata merged in;
- a client's close frame is forwarded and answered with a close frame echoing its status code;
- at ``stop()`` every client gets a close frame 1001 ("going away");
- beyond ``max_clients`` a connection is refused with HTTP 503, and a handshake not complete in
  ``handshake_timeout_s`` is dropped (counted, never a traceback).

The subprotocol negotiation is the SDK's: only ``foxglove.sdk.v1`` is accepted (HTTP 400 for a
client that offers only ``foxglove.websocket.v1``).
"""

from __future__ import annotations

import json
import logging
import select
import socket
import struct
import threading

_log = logging.getLogger(__name__)

_HEAD_MAX = 16384  # bytes of an HTTP handshake head
_SEND_TIMEOUT_S = 10.0  # a viewer that takes nothing for this long is dropped
_OP_TEXT, _OP_CLOSE = 0x1, 0x8


def frame(opcode: int, payload: bytes) -> bytes:
    """One unmasked (server-to-client) WebSocket frame, FIN set."""
    n = len(payload)
    if n < 126:
        head = struct.pack('!BB', 0x80 | opcode, n)
    elif n < 65536:
        head = struct.pack('!BBH', 0x80 | opcode, 126, n)
    else:
        head = struct.pack('!BBQ', 0x80 | opcode, 127, n)
    return head + payload


def parse_frame(buf: bytes | bytearray, pos: int = 0) -> tuple[bool, int, bytes, int] | None:
    """(fin, opcode, payload (unmasked), end) of the frame at ``pos``, or None if incomplete."""
    if len(buf) - pos < 2:
        return None
    b0, b1 = buf[pos], buf[pos + 1]
    n = b1 & 0x7F
    i = pos + 2
    if n == 126:
        if len(buf) - i < 2:
            return None
        n = struct.unpack_from('!H', buf, i)[0]
        i += 2
    elif n == 127:
        if len(buf) - i < 8:
            return None
        n = struct.unpack_from('!Q', buf, i)[0]
        i += 8
    mask = None
    if b1 & 0x80:
        if len(buf) - i < 4:
            return None
        mask = bytes(buf[i : i + 4])
        i += 4
    if len(buf) - i < n:
        return None
    payload = bytes(buf[i : i + n])
    if mask is not None and n:
        payload = (
            bytes(b ^ mask[k & 3] for k, b in enumerate(payload)) if n <= 125 else _unmask(payload, mask)
        )
    return bool(b0 & 0x80), b0 & 0x0F, payload, i + n


def _unmask(payload: bytes, mask: bytes) -> bytes:
    import numpy as np

    data = np.frombuffer(payload, np.uint8)
    key = np.resize(np.frombuffer(mask, np.uint8), data.size)
    return (data ^ key).tobytes()


def _read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """The HTTP head (through the blank line) and whatever followed it; ValueError if none."""
    buf = b''
    while b'\r\n\r\n' not in buf:
        if len(buf) > _HEAD_MAX:
            raise ValueError('handshake head too long')
        chunk = sock.recv(4096)
        if not chunk:
            raise ValueError('closed during the handshake')
        buf += chunk
    end = buf.index(b'\r\n\r\n') + 4
    return buf[:end], buf[end:]


class FoxgloveFront:
    """The public listener; ``backend_port``: the SDK server's port on 127.0.0.1."""

    def __init__(
        self,
        host: str,
        port: int,
        backend_port: int,
        metadata: dict[str, str],
        max_clients: int = 16,
        handshake_timeout_s: float = 5.0,
        backlog: int = 64,
    ) -> None:
        self.backend_port = int(backend_port)
        self.metadata = dict(metadata)
        self.max_clients = int(max_clients)
        self.handshake_timeout_s = float(handshake_timeout_s)
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
        family, _, _, _, addr = infos[0]
        self._lsock = socket.socket(family, socket.SOCK_STREAM)
        self._lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._lsock.bind(addr)
            self._lsock.listen(backlog)
        except OSError:
            self._lsock.close()
            raise
        self._lock = threading.Lock()
        self._clients: set[socket.socket] = set()
        self._stop = threading.Event()
        self.connections = 0  # handshakes relayed
        self.refused = 0  # beyond max_clients (HTTP 503)
        self.dropped = 0  # handshake timeouts, resets, bad heads
        self.closes_answered = 0  # client close frames answered
        self._thread = threading.Thread(target=self._accept_loop, name='foxglove-front', daemon=True)

    @property
    def port(self) -> int:
        return self._lsock.getsockname()[1]

    def start(self) -> FoxgloveFront:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        try:
            self._lsock.close()
        except OSError:
            pass
        with self._lock:
            clients = list(self._clients)
        for c in clients:
            try:
                c.settimeout(0.5)
                c.sendall(frame(_OP_CLOSE, struct.pack('!H', 1001) + b'server stopping'))
            except OSError:
                pass
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)

    def _accept_loop(self) -> None:
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self._lsock], [], [], 0.5)
                if not r:
                    continue
                conn, _peer = self._lsock.accept()
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            with self._lock:
                full = len(self._clients) >= self.max_clients
                if not full:
                    self._clients.add(conn)
            if full:
                self.refused += 1
                threading.Thread(target=_refuse, args=(conn,), daemon=True).start()
                continue
            threading.Thread(
                target=self._serve, args=(conn,), name='foxglove-front-client', daemon=True
            ).start()

    def _serve(self, client: socket.socket) -> None:
        backend = None
        try:
            client.settimeout(self.handshake_timeout_s)
            head, rest = _read_head(client)
            backend = socket.create_connection(('127.0.0.1', self.backend_port), timeout=5.0)
            backend.sendall(head + rest)
            reply, after = _read_head(backend)
            client.sendall(reply)
            if b' 101 ' not in reply.split(b'\r\n', 1)[0]:
                if after:
                    client.sendall(after)
                return  # the SDK refused it (e.g. subprotocol): relayed
            self.connections += 1
            for s in (client, backend):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                s.settimeout(_SEND_TIMEOUT_S)
            if not self._relay(client, backend, bytearray(after)):
                # stopping, or the viewer vanished: close the SDK's side properly (masked, key 0)
                backend.sendall(b'\x88\x82\x00\x00\x00\x00' + struct.pack('!H', 1001))
        except (OSError, ValueError) as exc:
            self.dropped += 1
            _log.debug('foxglove front: connection dropped: %s', exc)
        finally:
            with self._lock:
                self._clients.discard(client)
            for s in (client, backend):
                if s is not None:
                    try:
                        s.close()
                    except OSError:
                        pass

    def _relay(self, client: socket.socket, backend: socket.socket, down: bytearray) -> bool:
        """Relay until one side closes; True when the close was passed on to the SDK."""
        injected = False
        up = bytearray()  # client bytes not yet parsed (close detection only)
        while not self._stop.is_set():
            if not injected and down:
                got = parse_frame(down)
                if got is not None:
                    _fin, op, payload, end = got
                    if op == _OP_TEXT:
                        payload = self._with_metadata(payload)
                    client.sendall(frame(op, payload) if op == _OP_TEXT else bytes(down[:end]))
                    del down[:end]
                    injected = op == _OP_TEXT
                    if injected and down:
                        client.sendall(bytes(down))
                        down.clear()
                    continue
            r, _, _ = select.select([client, backend], [], [], 0.5)
            if backend in r:
                data = backend.recv(65536)
                if not data:  # the SDK closed it: tell the viewer properly
                    client.sendall(frame(_OP_CLOSE, struct.pack('!H', 1001)))
                    return True
                if injected:
                    client.sendall(data)
                else:
                    down += data
            if client in r:
                data = client.recv(65536)
                if not data:
                    return False
                backend.sendall(data)
                up += data
                while True:
                    got = parse_frame(up)
                    if got is None:
                        break
                    _fin, op, payload, end = got
                    del up[:end]
                    if op == _OP_CLOSE:
                        code = payload[:2] if len(payload) >= 2 else struct.pack('!H', 1000)
                        client.sendall(frame(_OP_CLOSE, code))
                        self.closes_answered += 1
                        return True
        return False

    def _with_metadata(self, payload: bytes) -> bytes:
        try:
            msg = json.loads(payload)
        except ValueError:
            return payload
        if isinstance(msg, dict) and msg.get('op') == 'serverInfo':
            meta = msg.get('metadata') if isinstance(msg.get('metadata'), dict) else {}
            msg['metadata'] = {**meta, **self.metadata}
            return json.dumps(msg, separators=(',', ':')).encode()
        return payload


def _refuse(conn: socket.socket) -> None:
    body = b'too many Foxglove clients\n'
    try:
        conn.settimeout(2.0)
        conn.sendall(
            b'HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain\r\n'
            b'Content-Length: %d\r\nRetry-After: 5\r\nConnection: close\r\n\r\n%s' % (len(body), body)
        )
    except OSError:
        pass
    finally:
        try:
            conn.close()
        except OSError:
            pass
