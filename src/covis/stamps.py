"""Time stamps as integer nanoseconds, shared by every package.

A source's clock may be absolute (a recording's stamps, about 1.7e9 s): a float in
seconds then has a resolution of about 2.4e-7 s, and a difference such as
``t - t_phase`` of two such floats is not the difference of the stamps.  So every
message carries its stamp as integer nanoseconds (``t_ns``) beside the float seconds
(``t_s``), and a component that computes with time keeps an integer origin
(:class:`Elapsed`) and derives float seconds only from integer differences,
``(t_ns - t0_ns) / 1e9``: its results do not depend on the stamps' origin.
"""

from __future__ import annotations

__all__ = ["NS_PER_S", "Elapsed", "ns_from_s", "stamp_ns", "stamp_text"]

NS_PER_S = 1_000_000_000


def ns_from_s(t_s: float) -> int:
    """``t_s`` seconds as integer nanoseconds (nearest)."""
    return round(t_s * NS_PER_S)


def stamp_ns(t_ns: int | None, t_s: float) -> int:
    """A message's stamp in integer nanoseconds: ``t_ns`` when the source gave one, else
    ``t_s`` rounded (messages built by hand with float seconds only)."""
    return int(t_ns) if t_ns is not None else ns_from_s(float(t_s))


def stamp_text(t_ns: int, decimals: int = 6) -> str:
    """``t_ns`` as seconds with ``decimals`` digits, exactly (no float in between;
    rounded half up)."""
    if not 0 <= decimals <= 9:
        raise ValueError("decimals must be in 0..9")
    unit = 10 ** (9 - decimals)
    q = (t_ns + unit // 2) // unit          # in units of 10^-decimals s
    sign = "-" if q < 0 else ""
    whole, frac = divmod(abs(q), 10 ** decimals)
    return f"{sign}{whole}.{frac:0{decimals}d}" if decimals else f"{sign}{whole}"


class Elapsed:
    """Seconds since an integer origin: the first stamp it is given (or ``t0_ns``)."""

    def __init__(self, t0_ns: int | None = None) -> None:
        self.t0_ns = t0_ns

    def s(self, t_ns: int) -> float:
        """Seconds from the origin to ``t_ns`` (the first call sets the origin)."""
        if self.t0_ns is None:
            self.t0_ns = int(t_ns)
        return (int(t_ns) - self.t0_ns) / NS_PER_S
