"""Where a recording's trials start and end: the one rule for a bag read back
(:func:`~.bags.read_bag_trials`) and for the trial recorder while it records
(:mod:`.recording`). Fed the messages in record order, :class:`TrialSplitter` says which
trial each one belongs to (docs/tasks.md, "Trials in a bag"):

- a trial starts with a state message of the task while no trial runs; each state starts at
  the first sample recorded at or after its message; names match the task's without case
  and surrounding blanks; a repeated message of the running state is no transition;
- a trial ends at an end-state message (which belongs to it), at the task's first state
  again while a later state runs (the next trial starts), or -- the idle timeout -- with its
  last sample when the next message comes more than ``idle_timeout`` after it;
- samples while no trial runs belong to no trial.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from rcbht_monitor.taxonomy.task import Task

IDLE, RESTART, END = "idle", "restart", "end"  # why a trial ended (``end:<state>``)


@dataclass
class OpenTrial:
    """A trial being split off: its samples (the caller's indices), its states (index of
    the sample each starts at, name), the states announced but not yet reached."""

    start_ns: int
    samples: list[int] = field(default_factory=list)
    states: list[tuple[int, str]] = field(default_factory=list)
    pending: list[str] = field(default_factory=list)
    name: str | None = None
    last_ns: int = 0  # record time of its last sample
    ended: str = ""   # IDLE, RESTART, ``end:<state>``, or the caller's reason

    @property
    def last(self) -> str:
        """The state announced last."""
        return self.pending[-1] if self.pending else self.states[-1][1]


@dataclass
class Step:
    """What one message did: the trial it ended first (``closed``), the trial it belongs to
    (``trial``; None: no trial), whether it started that trial, and the state name outside
    the task it carried (``unknown``; it changes nothing)."""

    closed: OpenTrial | None = None
    trial: OpenTrial | None = None
    started: bool = False
    unknown: str | None = None


class TrialSplitter:
    """Splits a stream of state messages and wrench samples (record order) into trials."""

    def __init__(self, task: Task) -> None:
        self.task = task
        self.known = {s.lower(): s for s in (*task.states, *task.end_states)}
        self.idle_ns = round(task.idle_timeout * 1e9)
        self.current: OpenTrial | None = None

    def _close(self, why: str) -> OpenTrial | None:
        cur, self.current = self.current, None
        if cur is not None:
            cur.ended = why
        return cur

    def idle(self, ts: int) -> OpenTrial | None:
        """The running trial, ended, when ``ts`` lies more than the idle timeout after its
        last sample (else None)."""
        cur = self.current
        if cur is not None and cur.samples and ts - cur.last_ns > self.idle_ns:
            return self._close(IDLE)
        return None

    def sample(self, ts: int, k: int) -> Step:
        """Wrench sample ``k`` recorded at ``ts`` (ns)."""
        closed = self.idle(ts)
        cur = self.current
        if cur is None:
            return Step(closed)
        cur.states += [(k, s) for s in cur.pending]
        cur.pending = []
        cur.samples.append(k)
        cur.last_ns = ts
        return Step(closed, cur)

    def state(self, ts: int, text: str) -> Step:
        """A state message recorded at ``ts`` (ns)."""
        closed = self.idle(ts)
        state = self.known.get(text.strip().lower())
        if state is None:
            return Step(closed, self.current, unknown=text.strip())
        if state in self.task.end_states:
            cur = self.current
            return Step(self._close(f"{END}:{state}"), cur) if cur is not None else Step(closed)
        cur = self.current
        if cur is not None and state == self.task.states[0] and cur.last != state:
            closed, cur = self._close(RESTART), None  # the first state again: the next trial
        if cur is None:
            cur = self.current = OpenTrial(ts, pending=[state])
            return Step(closed, cur, started=True)
        if state != cur.last:  # else a repeated message of the running state
            cur.pending.append(state)
        return Step(closed, cur)

    def finish(self, why: str) -> OpenTrial | None:
        """End the running trial (the recording ends); None when none runs."""
        return self._close(why)
