"""The sockets of a simulated autopilot: every peer that talks to it is answered, as ArduPilot's SERIAL0 and UDP are.

`udpout:HOST:PORT` pushes to that address (the adapter listens there) and also answers any peer that sends to the
endpoint's own socket (a second ground station); `udpin:HOST:PORT` binds there and answers whoever sends;
`tcpin:HOST:PORT` is a TCP server like SITL's SERIAL0 (5760 + 10*I), one stream per client. Everything sent goes to
every peer (MAVLink carries target ids); loopback only in the project's own use.
"""

from __future__ import annotations

import errno
import socket
import time

UDP_PEER_TIMEOUT_S = 10.0  # a UDP peer silent this long is dropped (the udpout target never is)
RECV_BYTES = 65536


class Peers:
    """Non-blocking sockets: `receive()` -> [(peer, bytes)], `write(bytes)` to every peer (pymavlink's file API)."""

    def __init__(self, url: str, clock=time.monotonic) -> None:
        kind, _, address = url.partition(":")
        host, _, port = address.rpartition(":")
        if kind not in ("udpout", "udpin", "tcpin") or not host or not port.isdigit():
            raise ValueError(f"url must be udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT: got {url!r}")
        self.kind, self._clock = kind, clock
        self._target = (host, int(port)) if kind == "udpout" else None
        self._udp_peers: dict[tuple[str, int], float] = {}  # address -> last heard (clock)
        self._tcp_clients: dict[tuple[str, int], socket.socket] = {}
        self._server: socket.socket | None = None
        self._udp: socket.socket | None = None
        if kind == "tcpin":
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind((host, int(port)))
            self._server.listen(8)
            self._server.setblocking(False)
        else:
            self._udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._udp.bind((host, int(port)) if kind == "udpin" else ("127.0.0.1" if host == "127.0.0.1" else "", 0))
            self._udp.setblocking(False)
        self.errors = 0

    @property
    def local_address(self) -> tuple[str, int]:
        return (self._server or self._udp).getsockname()

    @property
    def peer_count(self) -> int:
        return len(self._tcp_clients) + len(self._udp_peers) + (self._target is not None)

    def receive(self) -> list[tuple[tuple[str, int], bytes]]:
        """What arrived since the last call, per peer (a TCP stream's bytes may split a frame: parse per peer)."""
        got: list[tuple[tuple[str, int], bytes]] = []
        if self._server is not None:
            self._accept()
            for address, client in list(self._tcp_clients.items()):
                try:
                    data = client.recv(RECV_BYTES)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                if not data:
                    self._drop(address)
                else:
                    got.append((address, data))
            return got
        now = self._clock()
        while True:
            try:
                data, address = self._udp.recvfrom(RECV_BYTES)
            except BlockingIOError:
                break
            except OSError:  # ICMP port unreachable from a peer that went away
                self.errors += 1
                continue
            if address != self._target:
                self._udp_peers[address] = now
            got.append((address, data))
        for address, heard in list(self._udp_peers.items()):
            if now - heard > UDP_PEER_TIMEOUT_S:
                del self._udp_peers[address]
        return got

    def write(self, data: bytes) -> None:
        if self._server is not None:
            for address, client in list(self._tcp_clients.items()):
                try:
                    client.sendall(data)
                except OSError:
                    self._drop(address)
            return
        for address in ([self._target] if self._target else []) + list(self._udp_peers):
            try:
                self._udp.sendto(data, address)
            except OSError as exc:
                if exc.errno not in (errno.ECONNREFUSED, errno.EAGAIN):
                    raise
                self.errors += 1

    def close(self) -> None:
        for address in list(self._tcp_clients):
            self._drop(address)
        for s in (self._server, self._udp):
            if s is not None:
                s.close()

    def _accept(self) -> None:
        while True:
            try:
                client, address = self._server.accept()
            except BlockingIOError:
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._tcp_clients[address] = client

    def _drop(self, address) -> None:
        client = self._tcp_clients.pop(address, None)
        if client is not None:
            client.close()
