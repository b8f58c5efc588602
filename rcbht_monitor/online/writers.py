"""Telling the writers of one topic apart by the sequence numbers of their messages (the
segmenter's wrench and controller_state inputs)."""

from __future__ import annotations

import math
import time


class Writers:
    """Tells the writers of one topic apart. rclpy's message info has no publisher GID, but
    each writer numbers its messages 1, 2, ... (``publication_sequence_number``): a message
    continues the writer whose last number is the closest below its own (and whose last
    source stamp is not later), unless it is closer behind (at most ``SLACK``) another
    writer's last number: that writer's, repeated or reordered (its stamp is then
    rejected); any other opens a new writer. Writers silent for longer than a timeout are
    forgotten (:meth:`forget`)."""

    MAX_GAP = 1_000_000  # a jump larger than this opens a new writer
    SLACK = 64

    def __init__(self) -> None:
        self.last: dict[int, tuple[int, int, float]] = {}  # key -> (seq, source, wall)
        self.opened = 0

    def which(self, seq: int | None, source_ns: int = 0) -> tuple[int, int]:
        """The writer of one message.

        Args:
            seq: the message's ``publication_sequence_number`` (None: unknown, e.g. a
                latched history message).
            source_ns: its DDS source timestamp, ns (0: unknown).

        Returns:
            ``(writer key, messages lost just before this one)``; key 0 without a number.
        """
        if seq is None:
            return 0, 0
        if len(self.last) == 1:  # the common case: the one writer's next message
            key, (last, src, _) = next(iter(self.last.items()))
            if seq == last + 1 and not (source_ns and src > source_ns):
                self.last[key] = (seq, source_ns, time.monotonic())
                return key, 0
        best, gap = None, self.MAX_GAP + 1
        for key, (last, src, _) in self.last.items():
            if last < seq and seq - last < gap and not (source_ns and src > source_ns):
                best, gap = key, seq - last
        back = min(((last - seq, k) for k, (last, _, _) in self.last.items()
                    if 0 <= last - seq <= self.SLACK), default=None)
        if back is not None and (best is None or back[0] < gap - 1):
            return back[1], 0  # closer behind a writer than ahead of any (ties: ahead)
        if best is None:
            self.opened += 1
            best, gap = self.opened, 1
        self.last[best] = (seq, source_ns, time.monotonic())
        return best, gap - 1

    def wall(self, key: int | None) -> float:
        """When (monotonic) the last message of writer ``key`` arrived; -inf for a writer
        it does not know."""
        return self.last[key][2] if key in self.last else -math.inf

    def forget(self, timeout: float) -> bool:
        """Forget the writers silent for longer than ``timeout`` s.

        Returns:
            True if one was forgotten.
        """
        now = time.monotonic()
        n = len(self.last)
        self.last = {k: v for k, v in self.last.items() if now - v[2] <= timeout}
        return len(self.last) < n
