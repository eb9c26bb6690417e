"""A DWM1001 module on a pseudo-terminal, speaking the documented protocols (test helper).

The module starts in the generic (TLV) API mode, as PANS firmware does at power-up:

- TLV: answers ``dwm_loc_get`` (``0x0C 0x00``) with ``0x40 0x01 0x00``, ``0x41 0x0D`` + its
  position, ``0x49 <len> <cnt>`` + per anchor (addr uint16, distance uint32 mm, quality uint8,
  position 3 x int32 mm, qf uint8), little endian; anything else gets ``0x40 0x01 0x01``.
- two carriage returns within a second enter the shell: banner, ``dwm> `` prompt; typed
  characters are echoed; ``lec`` toggles the CSV stream ``DIST,n,AN0,<addr>,x,y,z,d,...,POS,...``
  at ``rate_hz``.
- ``line`` mode prints ``<fmt>`` lines for a peer-to-peer firmware from the start.

The pty sits behind a stable symlink; :meth:`unplug` closes it (the host side sees EIO) and
:meth:`replug` creates a new pty and points the symlink at it, as udev does with
``/dev/serial/by-id``.  Encoding here is written independently of the parsers under test.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import time
import tty
from pathlib import Path

import numpy as np

BANNER = (b"\r\nDWM1001 TWR Real Time Location System\r\n\r\nCopyright :  2016-2019 LEAPS and "
          b"Decawave\r\nLicense   :  Please visit https://decawave.com/dwm1001_license\r\n"
          b"Compiled  :  Mar 26 2019 12:24:13\r\n\r\nHelp      :  ? or help\r\n\r\ndwm> ")


class Dwm1001Emulator:
    def __init__(
        self,
        link: Path,
        anchors: dict[str, tuple[float, float, float, float]],
        *,
        mode: str = "tlv",
        rate_hz: float = 20.0,
        garbage_every: int = 0,
        split_frames: bool = False,
        line_fmt: str = "RANGE {me} -> {peer} : {mm} mm",
        me: str = "1A2B",
        seed: int = 0,
    ) -> None:
        self.link = Path(link)
        self.anchors = dict(anchors)       # address -> (x, y, z, distance) in metres
        self.mode = mode                   # "tlv", "shell" (reached via \r\r), "line"
        self.rate_hz = rate_hz
        self.garbage_every = garbage_every
        self.split_frames = split_frames
        self.line_fmt = line_fmt
        self.me = me
        self.rng = np.random.default_rng(seed)
        self.received = bytearray()
        self.frames_sent = 0
        self.mute = False                  # when True: no frames at all (wrong baud/mode)
        self._start_mode = mode
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._master: int | None = None
        self._slave: int | None = None
        self._thread: threading.Thread | None = None
        self._reset_state()

    # -- lifecycle ---------------------------------------------------------------------------
    def _reset_state(self) -> None:
        self.state = "tlv" if self._start_mode in ("tlv", "shell") else "line"
        self.streaming = self.state == "line"
        self._cr_times: list[float] = []
        self._typed = bytearray()
        self._tlv = bytearray()
        self._next_emit = time.monotonic()

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        tmp = self.link.with_name(self.link.name + ".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(slave))
        os.replace(tmp, self.link)
        self._master, self._slave = master, slave

    def start(self) -> Dwm1001Emulator:
        self._open_pty()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()
        return self

    def unplug(self) -> None:
        with self._lock:
            for fd in (self._master, self._slave):
                if fd is not None:
                    os.close(fd)
            self._master = self._slave = None
            self.link.unlink(missing_ok=True)

    def replug(self) -> None:
        with self._lock:
            self._reset_state()            # a power-cycled module is back in TLV mode
            self._open_pty()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.unplug()

    # -- protocol ----------------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        if self._master is None:
            return
        try:
            os.write(self._master, data)
        except OSError:
            pass

    def _loop(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                fd = self._master
            if fd is None:
                time.sleep(0.01)
                continue
            try:
                ready, _, _ = select.select([fd], [], [], 0.005)
                data = os.read(fd, 4096) if ready else b""
            except OSError:
                data = b""
            with self._lock:
                if self._master is None:
                    continue
                if data:
                    self.received.extend(data)
                    self._on_input(data)
                self._emit_stream()

    def _on_input(self, data: bytes) -> None:
        for byte in data:
            if self.state == "tlv":
                self._tlv_byte(byte)
            elif self.state == "shell":
                self._shell_byte(byte)

    def _tlv_byte(self, byte: int) -> None:
        now = time.monotonic()
        if byte == 0x0D:
            self._cr_times = [t for t in self._cr_times if now - t < 1.0] + [now]
            self._tlv.clear()
            if len(self._cr_times) >= 2:
                self.state = "shell"
                self._write(BANNER)
            return
        self._tlv.append(byte)
        if len(self._tlv) >= 2 and len(self._tlv) >= 2 + self._tlv[1]:
            req = bytes(self._tlv)
            self._tlv.clear()
            if req == b"\x0c\x00" and not self.mute:
                self._send_chunks(self.tlv_response())
            elif not self.mute:
                self._write(b"\x40\x01\x01")

    def _shell_byte(self, byte: int) -> None:
        if byte != 0x0D:
            self._typed.append(byte)
            self._write(bytes([byte]))       # echo
            return
        cmd = bytes(self._typed).strip()
        self._typed.clear()
        self._write(b"\r\n")
        if cmd == b"lec":
            self.streaming = not self.streaming
        elif cmd == b"quit":
            self.state = "tlv"
            self.streaming = False
            return
        if not self.streaming:
            self._write(b"dwm> ")

    def _emit_stream(self) -> None:
        if not self.streaming or self.mute or self.state not in ("shell", "line"):
            return
        now = time.monotonic()
        if now < self._next_emit:
            return
        self._next_emit = now + 1.0 / self.rate_hz
        out = self.lec_line() if self.state == "shell" else self.p2p_lines()
        self._send_chunks(out)

    def _send_chunks(self, frame: bytes) -> None:
        self.frames_sent += 1
        if self.garbage_every and self.frames_sent % self.garbage_every == 0:
            self._write(bytes(self.rng.integers(0, 256, size=7, dtype=np.uint8)))
        if self.split_frames and len(frame) > 4:
            cut = int(self.rng.integers(1, len(frame) - 1))
            self._write(frame[:cut])
            time.sleep(0.002)
            self._write(frame[cut:])
        else:
            self._write(frame)

    # -- encodings (independent of covis' parsers) ------------------------------------------
    def lec_line(self) -> bytes:
        parts = [f"DIST,{len(self.anchors)}"]
        for i, (addr, (x, y, z, d)) in enumerate(self.anchors.items()):
            parts.append(f"AN{i},{addr},{x:.2f},{y:.2f},{z:.2f},{d:.2f}")
        parts.append("POS,1.59,1.56,0.55,52")
        return (",".join(parts) + "\r\n").encode()

    def tlv_response(self) -> bytes:
        out = b"\x40\x01\x00" + b"\x41\x0d" + struct.pack("<iiiB", 1590, 1560, 550, 52)
        body = bytes([len(self.anchors)])
        for addr, (x, y, z, d) in self.anchors.items():
            body += struct.pack("<HIB", int(addr, 16), round(d * 1000), 87)
            body += struct.pack("<iiiB", round(x * 1000), round(y * 1000), round(z * 1000), 100)
        return out + bytes([0x49, len(body)]) + body

    def p2p_lines(self) -> bytes:
        return b"".join(
            (self.line_fmt.format(me=self.me, peer=addr, mm=round(d * 1000)) + "\r\n").encode()
            for addr, (_x, _y, _z, d) in self.anchors.items()
        )
