"""A separate process that reads DDS traffic off the loopback interface (needs root).

It knows nothing of covis: it captures the UDP packets of one DDS domain on ``lo``
(AF_PACKET), parses RTPS, learns each writer's topic and type name from the discovery
(SEDP) announcements, reassembles fragmented samples, and decodes every user sample
with rosbags' CDR deserializer, looked up by the ROS 2 type name derived from the DDS
type name.  Usage: ``python _rtps_sniffer.py DOMAIN SECONDS OUT.json``; prints ``ready``
once capturing and stops after SECONDS or on SIGTERM.  Output: a JSON list of {topic, dds_type, payload_hex, decoded}.
"""

from __future__ import annotations

import json
import signal
import socket
import struct
import sys
import time
from typing import Any

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4
SEDP_PUB_WRITER = bytes.fromhex("000003c2")
PID_SENTINEL, PID_TOPIC_NAME, PID_TYPE_NAME, PID_ENDPOINT_GUID = 0x0001, 0x0005, 0x0007, 0x005A


def _params(data: bytes, little: bool) -> dict[int, bytes]:
    """An RTPS parameter list -> pid -> value (first occurrence)."""
    out: dict[int, bytes] = {}
    fmt = "<HH" if little else ">HH"
    pos = 0
    while pos + 4 <= len(data):
        pid, length = struct.unpack_from(fmt, data, pos)
        pos += 4
        if pid == PID_SENTINEL:
            break
        out.setdefault(pid & 0x3FFF, data[pos:pos + length])
        pos += length
    return out


def _string(value: bytes, little: bool) -> str:
    (n,) = struct.unpack_from("<I" if little else ">I", value, 0)
    return value[4:4 + n - 1].decode("utf-8")


class RtpsParser:
    def __init__(self) -> None:
        self.endpoints: dict[bytes, tuple[str, str]] = {}   # writer GUID -> (topic, type)
        self.samples: dict[tuple[bytes, int], bytes] = {}    # (writer GUID, seq) -> payload
        self.frags: dict[tuple[bytes, int], dict[int, bytes]] = {}
        self.frag_size: dict[tuple[bytes, int], tuple[int, int]] = {}

    def packet(self, data: bytes) -> None:
        if len(data) < 20 or data[:4] != b"RTPS":
            return
        prefix = data[8:20]
        pos = 20
        while pos + 4 <= len(data):
            sub_id, flags = data[pos], data[pos + 1]
            little = bool(flags & 0x01)
            (length,) = struct.unpack_from("<H" if little else ">H", data, pos + 2)
            body = data[pos + 4: (pos + 4 + length) if length else len(data)]
            if sub_id == 0x0C and len(body) >= 20:       # INFO_SRC: new GUID prefix
                prefix = body[8:20]
            elif sub_id == 0x15:                          # DATA
                self._data(prefix, body, flags, little)
            elif sub_id == 0x16:                          # DATA_FRAG
                self._data_frag(prefix, body, flags, little)
            if length == 0:
                break
            pos += 4 + length

    def _data(self, prefix: bytes, body: bytes, flags: int, little: bool) -> None:
        e = "<" if little else ">"
        (to_qos,) = struct.unpack_from(e + "H", body, 2)
        writer_id = body[8:12]
        high, low = struct.unpack_from(e + "iI", body, 12)
        seq = (high << 32) | low
        pos = 4 + to_qos
        if flags & 0x02:                                  # inline QoS: skip the parameter list
            while pos + 4 <= len(body):
                pid, plen = struct.unpack_from(e + "HH", body, pos)
                pos += 4 + plen
                if pid == PID_SENTINEL:
                    break
        if not flags & 0x04:                              # no serialized data
            return
        self._sample(prefix + writer_id, seq, body[pos:])

    def _data_frag(self, prefix: bytes, body: bytes, flags: int, little: bool) -> None:
        e = "<" if little else ">"
        (to_qos,) = struct.unpack_from(e + "H", body, 2)
        writer_id = body[8:12]
        high, low = struct.unpack_from(e + "iI", body, 12)
        seq = (high << 32) | low
        frag_start, n_frags, frag_size, sample_size = struct.unpack_from(e + "IHHI", body, 20)
        pos = 4 + to_qos
        if flags & 0x02:
            while pos + 4 <= len(body):
                pid, plen = struct.unpack_from(e + "HH", body, pos)
                pos += 4 + plen
                if pid == PID_SENTINEL:
                    break
        key = (prefix + writer_id, seq)
        parts = self.frags.setdefault(key, {})
        self.frag_size[key] = (frag_size, sample_size)
        for k in range(n_frags):
            parts[frag_start + k] = body[pos + k * frag_size: pos + (k + 1) * frag_size]
        total = b"".join(parts[i] for i in sorted(parts))
        expected = -(-sample_size // frag_size)
        if len(parts) == expected and sorted(parts) == list(range(1, expected + 1)):
            self._sample(key[0], seq, total[:sample_size])

    def _sample(self, guid: bytes, seq: int, payload: bytes) -> None:
        if guid[12:] == SEDP_PUB_WRITER:
            little = payload[1] == 0x03                   # PL_CDR_LE
            p = _params(payload[4:], little)
            if PID_ENDPOINT_GUID in p and PID_TOPIC_NAME in p and PID_TYPE_NAME in p:
                self.endpoints[p[PID_ENDPOINT_GUID][:16]] = (
                    _string(p[PID_TOPIC_NAME], little), _string(p[PID_TYPE_NAME], little))
            return
        if guid[12:][3] & 0xC0:                            # builtin entity (vendor/spec)
            return
        self.samples.setdefault((guid, seq), payload)


def ros_type(dds: str) -> str:
    pkg, kind, _, name = dds.split("::")
    return f"{pkg}/{kind}/{name[:-1]}"


def main() -> None:
    domain, seconds, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    lo_port, hi_port = 7400 + 250 * domain, 7400 + 250 * (domain + 1)
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind(("lo", 0))
    sock.settimeout(0.1)
    print("ready", flush=True)
    parser = RtpsParser()
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
    deadline = time.monotonic() + seconds
    draining = False
    while time.monotonic() < deadline:
        if stop and not draining:           # stopped: read what is still queued, then end
            draining = True
            sock.setblocking(False)
        try:
            frame, addr = sock.recvfrom(1 << 16)
        except TimeoutError:
            continue
        except BlockingIOError:
            break
        if addr[2] == PACKET_OUTGOING or len(frame) < 14 + 20 + 8:
            continue
        ip = frame[14:]
        if ip[0] >> 4 != 4 or ip[9] != 17:                # IPv4 UDP only
            continue
        udp = ip[(ip[0] & 0x0F) * 4:]
        (dport,) = struct.unpack_from(">H", udp, 2)
        if lo_port <= dport < hi_port:
            parser.packet(udp[8:])

    from _runtime_wire import plain
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    rows: list[dict[str, Any]] = []
    for (guid, seq), payload in sorted(parser.samples.items(), key=lambda kv: kv[0][1]):
        if guid not in parser.endpoints:
            continue
        topic, dds_type = parser.endpoints[guid]
        pad = payload[3] & 0x03
        body = payload[: len(payload) - pad] if pad else payload
        decoded = plain(store.deserialize_cdr(body, ros_type(dds_type)))
        rows.append({"topic": topic, "dds_type": dds_type, "seq": seq,
                     "payload_hex": payload.hex(), "decoded": decoded})
    with open(out, "w") as fh:
        json.dump(rows, fh)


if __name__ == "__main__":
    main()
