"""Where the mission's messages come from: the message-source protocol and the loop.

A :class:`MessageSource` yields :class:`MissionEpoch` objects (the sensor messages of one
epoch) and is told each :class:`MissionOutput` (a simulator moves its robots by the
commands; a recording ignores them; a live bus publishes them).  Sources keep their
clocks as integer nanoseconds (``MissionEpoch.t_ns``), so absolute stamps (1.7e9 s) lose
no precision; floats in seconds appear only at the estimator's interface.  Sources: the
simulator (``covis.sim.mission_driver.SimSource``), a rosbag2/MCAP recording
(``covis.io.recording.RecordingSource``), and later the DDS bus.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Protocol, runtime_checkable

from covis.mission.messages import MissionEpoch, MissionOutput

__all__ = ["MessageSource", "drive"]


@runtime_checkable
class MessageSource(Protocol):
    """A stream of mission epochs, told what the mission answered to each."""

    def epochs(self) -> Iterator[MissionEpoch]:
        """The epochs in time order; the source ends the stream (end of a recording,
        the simulated mission finished)."""
        ...

    def act(self, output: MissionOutput) -> None:
        """The mission's output for the epoch just yielded (commands, sensor requests)."""
        ...


class _Steps(Protocol):
    def step(self, epoch: MissionEpoch) -> MissionOutput: ...


def drive(mission: _Steps, source: MessageSource,
          on_output: Callable[[MissionOutput], None] | None = None) -> Iterator[MissionOutput]:
    """Run ``mission`` on ``source``: each epoch in, its output back to the source."""
    for epoch in source.epochs():
        out = mission.step(epoch)
        source.act(out)
        if on_output is not None:
            on_output(out)
        yield out
