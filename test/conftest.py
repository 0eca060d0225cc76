"""Shared fixtures: an isolated ROS graph per test (own Context and ROS_DOMAIN_ID).

Domain ids come from :mod:`domain_ids`: lock files per machine, so two test runs at once never
share one; ``ILC_TEST_DOMAINS=20-39`` confines a run to those ids. The session's first id is
also its ``ROS_DOMAIN_ID``, for anything that starts ROS without being given an id.
"""

import os
import sys
import time

from domain_ids import DomainAllocator, DomainError
import pytest

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
# Keep the tests' DDS traffic on loopback (a user's explicit setting wins).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

_ALLOCATOR = None
WAIT_FOR_A_DOMAIN = 120.0       # s a run waits for a free id when others hold the whole range


def _allocator():
    global _ALLOCATOR
    if _ALLOCATOR is None:
        _ALLOCATOR = DomainAllocator.from_environment()
    return _ALLOCATOR


def next_domain_id():
    """Return a ROS_DOMAIN_ID of this session's (ILC_TEST_DOMAINS), locked against other runs."""
    return _allocator().next_id(timeout=WAIT_FOR_A_DOMAIN)


def pytest_configure(config):
    """Take the session's first domain id (a bad range or none free: one line, exit 4)."""
    try:
        os.environ['ROS_DOMAIN_ID'] = str(next_domain_id())
    except DomainError as exc:
        raise pytest.UsageError(str(exc)) from None


def pytest_unconfigure(config):
    """Give the session's domain ids back."""
    if _ALLOCATOR is not None:
        _ALLOCATOR.close()


@pytest.fixture
def domain_id():
    """Provide a fresh domain id for a test that starts processes."""
    return next_domain_id()


class RosGraph:
    """A private rclpy Context on its own domain, with one executor for all test nodes."""

    def __init__(self):
        import rclpy
        from ilc_ros.ros.node import make_executor
        self.domain_id = next_domain_id()
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = make_executor(self.context)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, condition, timeout=10.0, period=0.02):
        """Spin until ``condition()`` is true; returns whether it became true in time."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=period)
        return bool(condition())

    def spin_for(self, seconds, period=0.02):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=period)

    def close(self):
        import rclpy
        self.executor.shutdown()
        for node in self.nodes:
            if hasattr(node, 'close'):
                node.close()
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros():
    """Provide an isolated in-process ROS graph, torn down after the test."""
    graph = RosGraph()
    try:
        yield graph
    finally:
        graph.close()


def pytest_collection_modifyitems(config, items):
    """Skip the ``long`` tests unless ILC_LONG_TESTS=1 or ``-m`` names what to run."""
    if os.environ.get('ILC_LONG_TESTS') == '1' or config.getoption('markexpr'):
        return
    skip = pytest.mark.skip(reason='long: ILC_LONG_TESTS=1 (or -m long) runs it')
    for item in items:
        if 'long' in item.keywords:
            item.add_marker(skip)
