"""The namespace hosts' subnet: the first 10.231.N.0/24 no interface here uses, so a run beside another run, or
beside the namespaces a killed run left behind, gets addresses of its own."""

import pytest

from deploy.hosts.netns import free_subnet
from deploy.user_errors import UsageError


def test_the_first_subnet_no_interface_uses_is_taken():
    assert free_subnet(["127.0.0.1", "192.0.2.2"]) == "10.231.0"
    assert free_subnet(["127.0.0.1", "10.231.0.1"]) == "10.231.1"  # a stale run's operator veth holds .0
    assert free_subnet(["10.231.0.1", "10.231.1.1", "10.2310.2.1"]) == "10.231.2"  # 10.2310.x is another net


def test_a_machine_with_every_subnet_taken_is_told_so():
    with pytest.raises(UsageError, match="every 10.231.N.0/24 is in use"):
        free_subnet([f"10.231.{n}.1" for n in range(256)])
