"""Helpers for tests that run pairgs_node in a child process (own ROS_DOMAIN_ID, localhost only)."""

import contextlib
import itertools
import os
import random
import subprocess
import sys

_domains = itertools.count(random.Random(os.getpid()).randrange(100, 180))


def new_domain() -> int:
    """A ROS_DOMAIN_ID of its own per node (and its clients), so that tests never cross-talk."""
    return next(_domains) % 200 + 20


def node_env(domain):
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")


def start_node(domain, *ros_args, command=None, **popen):
    """pairgs_node as a child process; stdout and stderr merged into one text pipe. ``command``
    replaces ``python -m pairgs_ros.ros.node`` (the ROS arguments follow it)."""
    command = command or [sys.executable, "-m", "pairgs_ros.ros.node"]
    return subprocess.Popen([*command, "--ros-args", *ros_args],
                            env=node_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            **popen)


def stop_node(process, timeout=20):
    """SIGTERM, then the output; kill after ``timeout``."""
    if process.poll() is None:
        process.terminate()
    try:
        output, _ = process.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
    return output


@contextlib.contextmanager
def client_and_node(*ros_args, **start):
    """(QueryClient, pairgs_node child process) on a domain of their own, the client created first
    so that it sees every status; on leaving, both stop and the node's output holds no traceback."""
    from pairgs_ros.ros.client import QueryClient

    domain = new_domain()
    client = QueryClient(domain_id=domain)
    node = start_node(domain, *ros_args, **start)
    try:
        yield client, node
    finally:
        client.close()
        output = stop_node(node)
    assert "Traceback" not in output, output
