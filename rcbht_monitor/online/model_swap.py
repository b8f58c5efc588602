"""A monitor core whose model bundle can be replaced while it runs, between trials: the runs
announced before the replacement keep the bundle they started with (their late summaries and
prefix features included), every run announced after it is judged by the new one. One core,
one record per run, so no verdict is lost or doubled by a swap."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcbht_monitor.online.monitor import MonitorCore


@dataclass(frozen=True)
class Swap:
    """A replacement that took effect: ``old`` and ``new`` bundles, at the first run of
    ``trial``."""

    old: Any
    new: Any
    trial: str
    run: str


class SwappingMonitor(MonitorCore):
    """:class:`MonitorCore` with :meth:`swap`. Needs the announced runs (``announced``):
    a run's bundle is the current one when its ``trial_start`` is announced."""

    KEEP_BUNDLES = 16  # runs remembered with their bundle (more than the core keeps)

    def __init__(self, bundle: Any, announced, started: float | None = None) -> None:
        super().__init__(bundle, announced, started)
        self.current = bundle
        self.pending: Any = None
        self.by_run: dict[str, Any] = {}  # run -> its bundle, oldest first
        self.swaps: list[Swap] = []  # taken effect, not yet reported (the node drains it)

    def swap(self, bundle: Any) -> Any:
        """Judge the runs announced from now on with ``bundle`` (replaces a swap still
        waiting for its run).

        Returns:
            The bundle it replaced as pending, or None.
        """
        replaced, self.pending = self.pending, bundle
        return replaced

    def bundle_of(self, msg: dict[str, Any]) -> Any:
        """The bundle judging a message's run (the current one for a run not announced)."""
        return self.by_run.get(msg.get("run"), self.current)  # type: ignore[arg-type]

    def announce(self, msg: dict[str, Any]) -> list[tuple[str, dict, float]]:
        """As :meth:`MonitorCore.announce`; a new run first takes the pending bundle."""
        new = msg.get("run") not in self.announced.trials
        out = super().announce(msg)  # raises for a replayed announcement: nothing changes
        if new:
            if self.pending is not None:
                self.swaps.append(Swap(self.current, self.pending, msg["trial"], msg["run"]))
                self.current, self.pending = self.pending, None
            self.by_run[msg["run"]] = self.current
            while len(self.by_run) > self.KEEP_BUNDLES:
                self.by_run.pop(next(iter(self.by_run)))
        return out

    def summary(self, msg: dict[str, Any], received: float | None = None
                ) -> dict[str, Any] | None:
        self.bundle = self.bundle_of(msg)
        try:
            return super().summary(msg, received)
        finally:
            self.bundle = self.current

    def prefix(self, msg: dict[str, Any], received: float | None = None
               ) -> tuple[dict | None, dict | None]:
        self.bundle = self.bundle_of(msg)
        try:
            return super().prefix(msg, received)
        finally:
            self.bundle = self.current
