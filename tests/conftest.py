"""Test-session isolation for DDS, and the stepping kernels compiled on the idle core.

DDS: a ROS_DOMAIN_ID of this session's own and localhost-only discovery, set before any test imports rclpy
and inherited by every child process (children must be started with an environment built from os.environ:
the ROS wheels' bootstrapper needs LD_LIBRARY_PATH and its marker together, see docs/environment.md §2).

Kernels: a session starts ``python -m gyro_sim.core.compile_kernels`` on the layouts of
``kernel_layouts.txt`` at nice 19 (it takes only idle CPU), so that a cold machine compiles them while the
first tests run (each layout once: a test that needs one being compiled waits for it); the session ends
it by its process group. ``GYRO_TEST_KERNEL_WARMUP=0`` turns it off.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from kernel_warmup import kernel_layouts


def _session_domain_id() -> int:
    # Several sessions may run on one machine at once: derive the domain from the pid, 1..100, and let an
    # explicit GYRO_TEST_DOMAIN_ID override it. Domain 0 (the default) is never used by tests.
    explicit = os.environ.get("GYRO_TEST_DOMAIN_ID")
    if explicit is not None:
        return int(explicit)
    return 1 + os.getpid() % 100


os.environ["ROS_DOMAIN_ID"] = str(_session_domain_id())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    return int(os.environ["ROS_DOMAIN_ID"])


_warmup: subprocess.Popen[bytes] | None = None


def pytest_sessionstart(session: pytest.Session) -> None:
    global _warmup
    if os.environ.get("GYRO_TEST_KERNEL_WARMUP", "1") == "0":
        return
    try:
        _warmup = subprocess.Popen(
            ["nice", "-n", "19", sys.executable, "-m", "gyro_sim.core.compile_kernels", *kernel_layouts()],
            env=dict(os.environ),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # its own process group, ended below
        )
    except OSError:  # no nice(1): the tests compile what they need themselves
        _warmup = None


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _warmup is None or _warmup.poll() is not None:
        return
    os.killpg(_warmup.pid, signal.SIGTERM)
    try:
        _warmup.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(_warmup.pid, signal.SIGKILL)
        _warmup.wait()
