"""Fixtures every test package may use."""

import pytest

from deploy.processes import free_tcp_port
from transport.router import router_config
from transport.session import open_raw_session


@pytest.fixture
def loopback_router():
    """A Zenoh router session on a free 127.0.0.1 port, closed after the test: yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_raw_session(router_config([endpoint]))
    yield endpoint
    router.close()
