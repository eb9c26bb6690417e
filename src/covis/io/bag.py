"""Read ROS 2 bags (sqlite3 or MCAP storage) with ``rosbags``; no ROS installation needed.

A bag is a rosbag2 directory (``metadata.yaml`` + storage files) or a single ``.mcap`` /
``.db3`` file.  Messages come out in bag-time order, deserialized with the embedded
message definitions or, failing those, the ROS 2 Humble typestore.  A message that
cannot be decoded is yielded with ``msg=None`` and the decoding error, so a replay can
count it as a skip instead of stopping; a bag that cannot be opened or read raises
:class:`covis.errors.InputError` naming the file.
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path

from covis.errors import InputError

__all__ = ["BagInfo", "BagMessage", "BagReader", "bag_info", "iter_messages"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BagMessage:
    """One message: topic, type, bag receive time (ns), decoded message (None if undecodable)."""

    topic: str
    msgtype: str
    t_ns: int
    msg: object | None
    error: str | None = None


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds: topic -> message type, topic -> count, storage, time span (ns)."""

    path: Path
    topics: dict[str, str]
    counts: dict[str, int]
    start_ns: int
    end_ns: int
    message_count: int


def _reader(path: Path):  # type: ignore[no-untyped-def]
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise InputError("no such bag (file or directory)", source=str(path))
    if path.is_dir() and not (path / "metadata.yaml").exists():
        mcaps = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
        if len(mcaps) == 1:
            path = mcaps[0]
        else:
            raise InputError(
                "not a ROS 2 bag: no metadata.yaml and not exactly one .mcap/.db3 file",
                source=str(path),
            )
    if path.is_file() and path.suffix not in (".mcap", ".db3"):
        raise InputError("not a ROS 2 bag: expected a directory, .mcap or .db3", source=str(path))
    return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))


def _open_error(path: Path, exc: BaseException) -> InputError:
    detail = " ".join(str(exc).split()) or type(exc).__name__
    return InputError(f"cannot read bag (empty or corrupted?): {detail}", source=str(path))


class BagReader:
    """An open bag: ``info`` and ``messages()``; use as a context manager (opened once)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._reader = _reader(self.path)
        self._open = False

    def __enter__(self) -> BagReader:
        try:
            self._reader.open()
        except InputError:
            raise
        except Exception as exc:  # rosbags raises many error types for broken storage
            raise _open_error(self.path, exc) from None
        self._open = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._open:
            self._reader.close()
            self._open = False

    @property
    def info(self) -> BagInfo:
        r = self._reader
        try:
            topics = {c.topic: c.msgtype for c in r.connections}
            counts: dict[str, int] = {}
            for c in r.connections:
                counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
            n = int(r.message_count)
            return BagInfo(self.path, topics, counts, int(r.start_time) if n else 0,
                           int(r.end_time) if n else 0, n)
        except Exception as exc:
            raise _open_error(self.path, exc) from None

    def messages(self, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
        """Messages (optionally only ``topics``) in bag-time order."""
        r = self._reader
        conns = [c for c in r.connections if topics is None or c.topic in topics]
        if not conns:
            return
        it = r.messages(connections=conns)
        while True:
            try:
                conn, t_ns, raw = next(it)
            except StopIteration:
                return
            except Exception as exc:
                raise _open_error(self.path, exc) from None
            try:
                msg: object | None = r.deserialize(raw, conn.msgtype)
                err = None
            except Exception as exc:
                msg, err = None, f"{type(exc).__name__}: {exc}"
            yield BagMessage(conn.topic, conn.msgtype, int(t_ns), msg, err)


def bag_info(path: Path) -> BagInfo:
    """Open the bag, return its topics and counts; InputError if it cannot be read."""
    with BagReader(path) as br:
        return br.info


def iter_messages(path: Path, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
    """Yield the bag's messages (optionally only ``topics``) in bag-time order."""
    with BagReader(path) as br:
        yield from br.messages(topics)
