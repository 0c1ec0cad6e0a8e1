"""Shared pytest fixtures."""

import fcntl
import os
import random
import tempfile

import pytest


@pytest.fixture
def ros_domain():
    """An exclusive DDS domain id for one test, claimed with the same lock files as the Rust tests
    (abot_runtime::dds::DomainLease), so parallel tests never meet each other's traffic."""
    # 1..=101 as DomainLease::acquire, and for its reasons: 0 is the user's, and above 101 the
    # domain's ports lie in Linux's ephemeral range. From a random start, so that consecutive tests
    # seldom reuse a domain whose last participants may not have timed out yet.
    users = os.environ.get("ROS_DOMAIN_ID", "").strip()
    start = random.randrange(101)
    for k in range(101):
        domain = 1 + (start + k) % 101
        if str(domain) == users:
            continue  # the user's own graph's
        handle = open(os.path.join(tempfile.gettempdir(), f"abot-ros-domain-{domain}.lock"), "a")  # noqa: SIM115
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            yield domain
        finally:
            handle.close()
        return
    pytest.fail("no free DDS domain id in 1..101")
