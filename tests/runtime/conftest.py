"""DDS test fixtures: a loopback-only bus on a domain and partition of its own per test."""

from __future__ import annotations

import secrets

import pytest

pytest.importorskip("cyclonedds", reason="the dds extra (cyclonedds) is not installed")

from covis.runtime.bus import BusConfig


def fresh_bus_config() -> BusConfig:
    """Loopback network, a random domain id in 100..229 and a unique partition.

    The partition keeps parallel tests apart even when two of them draw the same domain.
    """
    return BusConfig(domain_id=100 + secrets.randbelow(130), network="loopback",
                     partition="covis-test-" + secrets.token_hex(6))


@pytest.fixture
def bus_config() -> BusConfig:
    return fresh_bus_config()
