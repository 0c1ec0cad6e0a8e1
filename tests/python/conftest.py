"""Shared pytest fixtures."""

import fcntl
import os
import tempfile

import pytest


@pytest.fixture
def ros_domain():
    """An exclusive DDS domain id for one test, claimed with the same lock files as the Rust tests
    (abot_runtime::dds::DomainLease), so parallel tests never meet each other's traffic."""
    start = os.getpid() % 131
    for k in range(131):
        domain = 100 + (start + k) % 131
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
    pytest.fail("no free DDS domain id in 100..230")
