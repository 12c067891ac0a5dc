"""deploy/run/processes.py's wait for a just-spawned router: true once its port accepts, false when it died first."""

import asyncio
import socket

from deploy.run.processes import free_tcp_port, until_listening


class Running:
    def poll(self):
        return None


class Exited:
    def poll(self):
        return 1


def test_until_listening_sees_the_port_accept_and_gives_up_when_the_process_exits():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        endpoint = f"tcp/127.0.0.1:{server.getsockname()[1]}"
        assert asyncio.run(until_listening(endpoint, Running(), timeout_s=5.0)) is True
    closed = f"tcp/127.0.0.1:{free_tcp_port()}"
    assert asyncio.run(until_listening(closed, Exited(), timeout_s=5.0)) is False  # at once: nothing will listen
    assert asyncio.run(until_listening(closed, Running(), timeout_s=0.3)) is False  # bounded


def test_a_free_port_is_none_of_the_ports_already_picked(monkeypatch):
    import deploy.run.processes as processes
    handed_out = iter([5000, 5000, 5001])  # the kernel may hand a released port out again

    class Socket:
        def __init__(self, *args):
            self.port = next(handed_out)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def bind(self, address):
            pass

        def getsockname(self):
            return ("127.0.0.1", self.port)

    monkeypatch.setattr(processes.socket, "socket", Socket)
    assert free_tcp_port() == 5000
    assert free_tcp_port(other_than=(5000,)) == 5001
