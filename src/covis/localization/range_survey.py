"""Declared range offsets: a survey of per-node and per-pair range offsets.

UWB ranges carry a constant offset per pair (antenna delays, antenna pattern of the
pair's geometry) that a parked or line-bound recording does not determine
(docs/tiers-uwb-case4.md, docs/tiers-uwb-case2.md).  A survey measured once, on a
calibration recording of the same module set / layout, declares them: per node (an antenna
delay, entering every range of the node: a pair's offset is ``o_a + o_b``) and per pair
(``a-b``), each with a 1-sigma.  The declared offsets are subtracted from the ranges
before the localizer; their sigma is the error the survey leaves per pair, constant over
the recording (the range tracker weighs each pair's ranges accordingly,
:meth:`RangeSurvey.pair_variance`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

__all__ = ["RangeSurvey", "pair_key", "parse_pair_key"]


def pair_key(a: str, b: str) -> tuple[str, str]:
    """The unordered pair as a sorted tuple (the survey's key)."""
    return (a, b) if a <= b else (b, a)


def parse_pair_key(key: str, nodes: Iterable[str]) -> tuple[str, str]:
    """``"a-b"`` -> the sorted pair of two distinct known node ids (``ValueError`` else).

    Node ids may contain ``-``: the key must split at exactly one ``-`` into two known
    ids."""
    known = set(nodes)
    splits = [(key[:k], key[k + 1:]) for k, c in enumerate(key) if c == "-"]
    found = [(a, b) for a, b in splits if a in known and b in known]
    if not found:
        if not splits:
            raise ValueError("a pair key is 'a-b' (two node ids joined by '-')")
        raise ValueError("names a node that is not in nodes")
    if len(found) > 1:
        raise ValueError("splits into node ids in more than one way")
    a, b = found[0]
    if a == b:
        raise ValueError("a pair of a node with itself")
    return pair_key(a, b)


@dataclass(frozen=True)
class RangeSurvey:
    """Surveyed range offsets: ``offset_m(a, b)`` is subtracted from every a-b range.

    ``node_offsets_m``: node -> its offset (enters each of its pairs once);
    ``pair_offsets_m``: sorted pair -> its offset (on top of the node offsets);
    ``node_sigma_m`` / ``pair_sigma_m``: the 1-sigma of each declared value.
    """

    node_offsets_m: Mapping[str, float] = field(default_factory=dict)
    pair_offsets_m: Mapping[tuple[str, str], float] = field(default_factory=dict)
    node_sigma_m: float = 0.0
    pair_sigma_m: float = 0.0

    def __bool__(self) -> bool:
        return bool(self.node_offsets_m or self.pair_offsets_m)

    def offset_m(self, a: str, b: str) -> float:
        """The declared offset of the a-b ranges (0 for a pair the survey does not name)."""
        return (self.node_offsets_m.get(a, 0.0) + self.node_offsets_m.get(b, 0.0)
                + self.pair_offsets_m.get(pair_key(a, b), 0.0))

    def pair_variance(self, a: str, b: str) -> float:
        """The variance the survey leaves on the a-b offset (sum over its declared terms)."""
        sn2, sp2 = self.node_sigma_m**2, self.pair_sigma_m**2
        return (sn2 * ((a in self.node_offsets_m) + (b in self.node_offsets_m))
                + sp2 * (pair_key(a, b) in self.pair_offsets_m))
