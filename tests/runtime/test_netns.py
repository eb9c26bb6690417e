"""Robots in separate network namespaces joined by a veth pair: the traffic crosses an
interface (no loopback shortcut, no multicast)."""

from __future__ import annotations

import secrets
import shutil
import subprocess
import sys

import pytest
import yaml

COVIS = (sys.executable, "-c", "from covis.cli import main; main()")


def _ip(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)


@pytest.fixture
def two_namespaces():
    """(ns_a, ns_b, iface_a, iface_b, addr_a, addr_b); skipped where netns is unavailable."""
    if shutil.which("ip") is None:
        pytest.skip("iproute2 (ip) is not installed")
    tag = secrets.token_hex(3)
    ns_a, ns_b = f"covis_a_{tag}", f"covis_b_{tag}"
    va, vb = f"cva{tag}", f"cvb{tag}"
    net = f"10.{200 + secrets.randbelow(50)}.{secrets.randbelow(250)}"
    probe = _ip("netns", "add", ns_a)
    if probe.returncode != 0:
        pytest.skip(f"network namespaces unavailable: {probe.stderr.strip()}")
    try:
        steps = [
            ("netns", "add", ns_b),
            ("link", "add", va, "type", "veth", "peer", "name", vb),
            ("link", "set", va, "netns", ns_a),
            ("link", "set", vb, "netns", ns_b),
            ("-n", ns_a, "addr", "add", f"{net}.1/24", "dev", va),
            ("-n", ns_b, "addr", "add", f"{net}.2/24", "dev", vb),
            ("-n", ns_a, "link", "set", va, "up"),
            ("-n", ns_b, "link", "set", vb, "up"),
            ("-n", ns_a, "link", "set", "lo", "up"),
            ("-n", ns_b, "link", "set", "lo", "up"),
        ]
        for step in steps:
            r = _ip(*step)
            if r.returncode != 0:
                pytest.skip(f"cannot set up veth between namespaces ({' '.join(step)}): "
                            f"{r.stderr.strip()}")
        yield ns_a, ns_b, va, vb, f"{net}.1", f"{net}.2"
    finally:
        _ip("netns", "del", ns_a)
        _ip("netns", "del", ns_b)


def _rx_packets(ns: str, iface: str) -> int:
    r = subprocess.run(["ip", "netns", "exec", ns, "cat",
                        f"/sys/class/net/{iface}/statistics/rx_packets"],
                       capture_output=True, text=True, timeout=10)
    return int(r.stdout.strip())


def test_a_robot_in_one_namespace_is_heard_in_another(two_namespaces) -> None:
    ns_a, ns_b, va, vb, addr_a, addr_b = two_namespaces
    common = ["--domain-id", "7", "--network", "unicast", "--peer", addr_a, "--peer", addr_b]
    rx0 = _rx_packets(ns_b, vb)
    robot = subprocess.Popen(["ip", "netns", "exec", ns_a, *COVIS, "node", "--role", "mav",
                              "--id", "mav0", "--sim", "default", "--interface", va, *common])
    try:
        # echo ends after the third message (its readiness is the messages themselves); the
        # deadlines only catch a hang: two fresh processes start on a shared machine
        echo = subprocess.run(["ip", "netns", "exec", ns_b, *COVIS, "echo", "/mav0/odom",
                               "--count", "3", "--timeout-s", "240", "--interface", vb,
                               *common], capture_output=True, text=True, timeout=300)
    finally:
        robot.terminate()
        try:
            robot.wait(timeout=60)
        except subprocess.TimeoutExpired:
            robot.kill()                 # no process left behind
            robot.wait()
    assert echo.returncode == 0, echo.stderr
    docs = [d for d in yaml.safe_load_all(echo.stdout) if d]
    assert len(docs) == 3
    assert all(d["header"]["frame_id"] == "mav0/odom" for d in docs)
    assert _rx_packets(ns_b, vb) - rx0 >= 3     # it came in over the veth
