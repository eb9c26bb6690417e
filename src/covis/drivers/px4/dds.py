"""Cyclone DDS plumbing for the PX4 link: participants per domain, PX4's QoS, loopback config.

QoS as PX4's uXRCE-DDS bridge uses it: PX4 publishes ``fmu/out/*`` best effort + transient
local (so our readers are best effort; a transient-local reader also gets the last status at
match time); PX4 subscribes ``fmu/in/*`` best effort + volatile, which a reliable writer (as
ROS 2 nodes use by default) and a best-effort writer both match - covis writes reliable,
keep-last 1, so a stalled link drops old setpoints instead of queueing them.  Every reader
and writer restricts the data representation to XCDR1 (plain CDR), as ROS 2 / Fast DDS use.
"""

from __future__ import annotations

from typing import Any

from covis.drivers.errors import Px4Error

__all__ = [
    "LOOPBACK_CONFIG",
    "in_writer_qos",
    "out_reader_qos",
    "participant",
    "px4_in_reader_qos",
    "px4_out_writer_qos",
]

# Loopback only, no multicast: tests, CI and single-host bring-up (agent on the same computer).
LOOPBACK_CONFIG = """<?xml version="1.0" encoding="UTF-8"?>
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain id="any">
    <General>
      <Interfaces><NetworkInterface name="lo"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
"""

_domains: dict[int, Any] = {}


def _dds() -> Any:
    try:
        import cyclonedds.domain
    except ImportError:
        raise Px4Error("the PX4 driver needs cyclonedds: pip install 'covis[dds]'") from None
    return cyclonedds.domain


def participant(domain_id: int, config_xml: str | None = None) -> Any:
    """A DomainParticipant on ``domain_id``; ``config_xml`` configures the domain the first
    time this process uses it (None: Cyclone's default, or ``CYCLONEDDS_URI``)."""
    d = _dds()
    if config_xml is not None and domain_id not in _domains:
        from cyclonedds.core import DDSException

        try:
            _domains[domain_id] = d.Domain(domain_id, config_xml)
        except DDSException as exc:
            # Already configured in this process (e.g. by the covis bus): join it as it is.
            if exc.code != DDSException.DDS_RETCODE_PRECONDITION_NOT_MET:
                raise Px4Error(f"DDS domain {domain_id}: cannot configure: {exc}") from None
    return d.DomainParticipant(domain_id)


def _qos(reliable: bool, transient_local: bool, depth: int) -> Any:
    from cyclonedds.core import Policy
    from cyclonedds.qos import Qos

    rel = Policy.Reliability.Reliable(0) if reliable else Policy.Reliability.BestEffort
    dur = Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile
    # XCDR1 (plain CDR) on the wire, what the agent's Fast DDS and ROS 2 nodes exchange.
    return Qos(rel, dur, Policy.History.KeepLast(depth),
               Policy.DataRepresentation(use_cdrv0_representation=True))


def in_writer_qos() -> Any:
    """covis -> PX4 (``fmu/in``): reliable, volatile, keep last 1."""
    return _qos(True, False, 1)


def out_reader_qos(transient_local: bool = False) -> Any:
    """PX4 -> covis (``fmu/out``): best effort; keep last 10 (odometry bursts)."""
    return _qos(False, transient_local, 10)


def px4_out_writer_qos() -> Any:
    """What PX4's bridge publishes with: best effort, transient local (fake PX4 in tests)."""
    return _qos(False, True, 1)


def px4_in_reader_qos() -> Any:
    """What PX4's bridge subscribes with: best effort, volatile (fake PX4 in tests)."""
    return _qos(False, False, 10)
