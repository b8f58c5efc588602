"""The settled part of an axis's cleaned primitives and MC pairs, kept between snapshots.

Online, the composer rebuilds every layer at each checkpoint from the closed segments so far
plus the open ones. The primitive clean-up (spec §2.3) and the MC pairing walk (§3.1) are
local: once a segment is closed, the cleaned primitives and the pairs well before it cannot
change any more. :class:`SettledAxis` keeps those, so a snapshot cleans and pairs only the
rows near the end. The MC clean-up cycles and everything above them are global (the
max-amplitude demotion of §3.2 reads the whole trial) and are rebuilt every time.

Offline encoding takes the same path with nothing settled yet, so both give the same rows.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .composites import MotionComposite, walk_pairs
from .primitives import Primitive, clean_primitives, settled_rows


@dataclass
class SettledAxis:
    """What no later segment of one axis can change: the cleaned primitives of its first
    ``n_rows`` labelled segments and the pairs of the walk's first ``n_paired`` primitives."""

    thresholds: tuple | None = None
    n_rows: int = 0
    prims: list[Primitive] = field(default_factory=list)
    n_paired: int = 0
    pairs: list[MotionComposite] = field(default_factory=list)

    def advance(self, rows: list[Primitive], n_final: int, thresholds: tuple,
                prim_cfg: Mapping[str, Any], mc_cfg: Mapping[str, Any]) -> None:
        """Settle what the closed segments fix for good. Called when idle, it takes that
        work off the path of the next snapshot.

        Args:
            rows: the axis's labelled segments.
            n_final: how many of them are closed (they never change).
            thresholds: the labelling thresholds they were labelled with.
            prim_cfg, mc_cfg: the profile's primitive and motion-composite settings.
        """
        if not self._valid(n_final, thresholds):
            self._restart(thresholds)
        amp, dur = prim_cfg["merge_amp_ratio"], prim_cfg["merge_dur_ratio"]
        rest = rows[self.n_rows:n_final]
        j = settled_rows(rest, len(rest), amp, dur)
        if j:
            self.prims += clean_primitives(rest[:j], amp, dur)
            self.n_rows += j
        more, self.n_paired = walk_pairs(self.prims, mc_cfg, self.n_paired,
                                         stop=len(self.prims))
        self.pairs += more

    def _restart(self, thresholds: tuple) -> None:
        self.thresholds, self.n_rows, self.prims, self.n_paired, self.pairs = \
            thresholds, 0, [], 0, []

    def lower_layers(self, rows: list[Primitive], n_final: int, thresholds: tuple,
                     prim_cfg: Mapping[str, Any], mc_cfg: Mapping[str, Any]
                     ) -> tuple[list[Primitive], list[MotionComposite]]:
        """The cleaned primitives and the paired MCs of ``rows``, from what is settled plus
        the rows after it. The MCs are new objects (the clean-up modifies them); the
        primitives are shared with later calls (read only).

        Args:
            rows, n_final, thresholds, prim_cfg, mc_cfg: as :meth:`advance`.
        """
        if not self._valid(n_final, thresholds):
            return SettledAxis(thresholds).lower_layers(rows, 0, thresholds, prim_cfg, mc_cfg)
        amp, dur = prim_cfg["merge_amp_ratio"], prim_cfg["merge_dur_ratio"]
        prims = self.prims + clean_primitives(rows[self.n_rows:], amp, dur)
        tail, _ = walk_pairs(prims, mc_cfg, self.n_paired)
        return prims, [m.copy() for m in self.pairs] + tail

    def _valid(self, n_final: int, thresholds: tuple) -> bool:
        """Whether the settled rows belong to rows closed so far with these thresholds."""
        return thresholds == self.thresholds and n_final >= self.n_rows
