"""Shared fixtures: an isolated ROS graph per test (own Context and ROS_DOMAIN_ID)."""

import itertools
import os
import sys
import time

import pytest

os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)
# Keep the tests' DDS traffic on loopback (a user's explicit setting wins).
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

# Domain ids 0..101 are all that isolate runs; start at a per-process offset so two test runs on
# one machine are unlikely to share one, and never use 0 (the default domain).
_DOMAINS = itertools.count((os.getpid() * 7) % 90)


def next_domain_id():
    """Return a ROS_DOMAIN_ID in 1..101 not used by this test session before."""
    return 1 + next(_DOMAINS) % 101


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
