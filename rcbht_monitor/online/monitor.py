"""The monitor core: state summaries and prefix features in; verdicts, ``p_failure`` updates,
at most one anytime alarm per trial, and the latched failure alarm out."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rcbht_monitor.learn.bundle import ModelBundle, alarm_record
from rcbht_monitor.learn.policy import (
    ContactAlarmState,
    checkpoint_alarms,
    contact_seen,
    may_alarm,
)
from rcbht_monitor.learn.scoring import PrefixScorer
from rcbht_monitor.online.messages import P_FAILURE_SCHEMA, add_latency
from rcbht_monitor.online.validation import InvalidMessageError, Runs

REISSUED = "reissued: composed before this monitor started"  # a repeat, maybe judged before
# what a verdict says when the model cannot judge (another profile or task)
UNKNOWN = {"verdict": "unknown", "outcome": "unknown", "p_failure": math.nan,
           "novelty": math.nan, "uncertain_reason": None}


@dataclass
class _Judged:
    """What the monitor remembers of one trial run."""

    done: set[str] = field(default_factory=set)
    pattern: list[float] | None = None  # the last pattern features a summary carried
    policy: ContactAlarmState | None = None
    alarm_t: float | None = None
    last_t: float = -math.inf


class MonitorCore:
    """Turns state summaries into verdicts (one per trial and checkpoint) and prefix
    features into ``p_failure`` updates and at most one anytime alarm per trial; latches the
    failure alarm from the first confident failure (``outcome`` failure; an uncertain
    outcome never latches) or anytime alarm of the current trial.

    Summaries and prefix features come from two composers, so a late message of the previous
    trial can follow the first of the next: each (trial, run) keeps its own state (the last
    few of them), and only a (trial, run) not seen before makes a new current trial.

    Provenance (``announced``: the node's): a message is judged only for a run the segmenter
    announced on ``rcbht/runs`` (:meth:`announce`); one that comes first waits (the last
    :attr:`HOLD`) until its run is announced, and is dropped two announcements later (a run
    that never ran: no verdict, no alarm); a run older than the current one never becomes
    current again (a replay). A verdict latches the alarm by
    :func:`~rcbht_monitor.learn.policy.checkpoint_alarms`; with a flag of
    :data:`~rcbht_monitor.learn.policy.NO_ALARM_FLAGS` (too short, no states, sparse samples)
    the anytime alarm does not fire either.

    A summary composed before ``started`` (wall time: a restarted monitor gets the latched
    summaries of the trials before) is judged again, its verdict flagged :data:`REISSUED`;
    one of a run older than the newest announced never touches the alarm.

    Args:
        bundle: the model bundle that judges.
        announced: the announced runs (None: provenance is not checked).
        started: when the node started (wall; None: nothing is reissued).
    """

    KEEP = 4
    HOLD = 32

    def __init__(self, bundle: ModelBundle, announced: Runs | None = None,
                 started: float | None = None) -> None:
        self.bundle = bundle
        self.started = started
        self.key: tuple | None = None  # the current trial run
        self.trial: str | None = None
        self.alarm = False  # the current trial's latch
        self.runs: dict[tuple, _Judged] = {}
        self.announced = announced
        self.held: list[tuple[str, dict, float, int]] = []  # kind, msg, received, when held
        self.dropped = 0  # held messages whose run was never announced

    def announce(self, msg: dict[str, Any]) -> list[tuple[str, dict, float]]:
        """A ``trial_start`` from ``rcbht/runs``.

        Returns:
            The held messages of its run, to judge now: ``(kind, msg, received)``, kind
            ``summary`` or ``prefix``.

        Raises:
            InvalidMessageError: a replayed announcement.
        """
        runs = self.announced
        if runs is None or not runs.announce(msg):
            return []
        out = [(k, m, r) for k, m, r, _ in self.held if m.get("run") == msg["run"]]
        keep = [h for h in self.held if h[1].get("run") != msg["run"]
                and h[3] > runs.announced - 2]
        self.dropped += len(self.held) - len(out) - len(keep)
        self.held = keep
        return out

    def _admit(self, kind: str, msg: dict[str, Any], received: float) -> bool:
        """The message's run was announced (else it is held).

        Raises:
            InvalidMessageError: a run announced for another trial (``run-mismatch``), or
                older than the current one (``stale-run``).
        """
        runs = self.announced
        if runs is None:
            return True
        if not runs.known(msg):
            self.held.append((kind, msg, received, runs.announced))
            if len(self.held) > self.HOLD:
                self.held.pop(0)
                self.dropped += 1
            return False
        key = (msg["trial"], msg.get("run"))
        if key not in self.runs and self.key is not None and \
                runs.index(msg["run"]) < runs.index(self.key[1]):
            raise InvalidMessageError("stale-run", f"{msg['run']} is older than {self.key[1]}")
        return True

    def _enter(self, msg: dict[str, Any], current: bool = True) -> tuple[tuple, _Judged]:
        """The message's trial run (a new one becomes the current trial, with ``current``)."""
        key = (msg["trial"], msg.get("run"))
        if key not in self.runs:
            model: PrefixScorer | None = self.bundle.anytime
            self.runs[key] = _Judged(policy=model.policy.start() if model else None)
            while len(self.runs) > self.KEEP:
                self.runs.pop(next(iter(self.runs)))
            if current:
                self.key, self.trial, self.alarm = key, msg["trial"], False
        return key, self.runs[key]

    def _reissued(self, msg: dict[str, Any]) -> bool:
        """A summary composed before this monitor started (its last wall stamp)."""
        walls = msg.get("walls")
        return bool(self.started and walls and walls[-1] < self.started)

    def _newest(self, msg: dict[str, Any]) -> bool:
        """The message's run is the newest announced (or runs are not checked)."""
        runs = self.announced
        return runs is None or runs.index(msg.get("run")) == runs.announced

    def _state_index(self, state: str | None) -> int:
        """The index of a prefix's state in the task (one past the last for a state the
        task does not know: a later state's threshold)."""
        states = self.bundle.config.states
        return states.index(state) if state in states else len(states)

    def _latch(self, key: tuple) -> None:
        if key == self.key:
            self.alarm = True

    def summary(self, msg: dict[str, Any], received: float | None = None
                ) -> dict[str, Any] | None:
        """The verdict of a state summary; latches the alarm on a confident failure.

        Args:
            msg: the ``rcbht/state_summary`` message.
            received: its arrival (wall; None: now).

        Returns:
            The verdict, or None for a checkpoint already judged or a message held for its
            run's announcement.

        Raises:
            InvalidMessageError: a run announced for another trial, or older than the
                current one.
        """
        received = received or time.time()
        if not self._admit("summary", msg, received):
            return None
        reissued = self._reissued(msg)
        key, run = self._enter(msg, current=not reissued or self._newest(msg))
        summary, flags = msg["summary"], list(msg.get("flags", []))
        if reissued:
            flags.append(REISSUED)
        if summary.get("pattern") is not None:
            run.pattern = summary["pattern"]
        cp = msg["checkpoint"]
        if cp in run.done:
            return None
        run.done.add(cp)
        t0 = time.perf_counter()
        if summary.get("pattern") is None:  # "as before": the run's earlier summary had them
            if run.pattern is None:
                flags.append("pattern-missing: no earlier summary of this run carried them")
            summary = {**summary, "pattern": run.pattern or []}
        verdict = {"trial": msg["trial"], **self.bundle.predict_summary(cp, summary)}
        if msg.get("profile") != self.bundle.profile:
            verdict.update(UNKNOWN)
            theirs, ours = msg.get("profile"), self.bundle.profile
            flags.append(f"profile-mismatch: summaries use {theirs}, model {ours}")
        if msg.get("task") != self.bundle.task.tag:
            verdict.update(UNKNOWN)
            flags.append(f"task-mismatch: summaries of task {msg.get('task')}, model "
                         f"{self.bundle.task.tag}")
        verdict["complete"] = bool(msg.get("complete", True))
        verdict["flags"] = flags
        verdict["decision_ms"] = round(1000 * (time.perf_counter() - t0), 3)
        add_latency(verdict, msg.get("state_wall"), msg.get("walls"), received)
        if run.alarm_t is not None:
            verdict["alarm_t"] = run.alarm_t
        if checkpoint_alarms(verdict["outcome"], flags):
            self._latch(key)
        return verdict

    def prefix(self, msg: dict[str, Any], received: float | None = None
               ) -> tuple[dict | None, dict | None]:
        """Score a ``rcbht/prefix`` message (arguments and errors as :meth:`summary`).

        Returns:
            ``(p_failure update, alarm verdict or None)``; ``(None, None)`` without an
            anytime model, for a repeated grid time or a message held for its run's
            announcement.
        """
        received = received or time.time()
        if not self._admit("prefix", msg, received):
            return None, None
        key, run = self._enter(msg)
        model = self.bundle.anytime
        if model is None or run.policy is None or msg["t"] <= run.last_t:
            return None, None
        run.last_t = msg["t"]
        t0 = time.perf_counter()
        flags = list(msg.get("flags", []))
        complete = bool(msg.get("complete", True))
        if msg.get("profile") != model.profile:
            p, fired, complete = math.nan, False, False  # no score, no alarm
            flags.append(f"profile-mismatch: features use {msg.get('profile')}, "
                         f"model {model.profile}")
        elif msg.get("task") != self.bundle.task.tag:
            p, fired, complete = math.nan, False, False
            flags.append(f"task-mismatch: features of task {msg.get('task')}, model "
                         f"{self.bundle.task.tag}")
        elif msg.get("eval_period") != model.eval_period:
            p, fired, complete = math.nan, False, False  # the policy counts the model's grid
            flags.append(f"eval-period-mismatch: segmenter {msg.get('eval_period')} s, model "
                         f"{model.eval_period} s (set the segmenter's eval_period)")
        else:
            x = np.asarray(msg["features"], float)
            p = float(model.p_failure_rows(x)[0])
            fired = may_alarm(flags) and run.policy.step(
                p, self._state_index(msg.get("state")),
                bool(contact_seen([msg["t"]], msg.get("contact"))[0]), x)
        novelty = run.policy.novelty if not math.isnan(p) else None
        update = {"schema": P_FAILURE_SCHEMA, "trial": msg["trial"], "run": msg.get("run"),
                  "t": msg["t"], "state": msg.get("state"), "p_failure": p, "alarm": fired,
                  "novelty": novelty, "complete": complete, "flags": flags}
        if not fired:
            return update, None
        # from the first sample at the task's period, as offline (a resampled stream's first
        # sample is the mean of the first period's)
        run.alarm_t = msg["t"] - float(msg.get("t_first", 0.0))
        self._latch(key)
        alarm = {**alarm_record(msg["trial"], run.alarm_t, p, novelty), "state": msg.get("state"),
                 "complete": complete, "flags": flags,
                 "decision_ms": round(1000 * (time.perf_counter() - t0), 3)}
        add_latency(alarm, msg.get("wall"), msg.get("walls"), received)
        return update, alarm


RECORD = ("trial", "checkpoint", "verdict", "p_failure", "failure_class", "outcome", "novelty",
          "uncertain_reason", "decision")


def verdict_record(v: dict[str, Any]) -> dict[str, Any]:
    """The ``rcbht predict`` schema of a verdict (plus latency when known)."""
    out = {k: v[k] if k != "decision" else v.get(k) for k in RECORD}  # None: an older node
    if v["checkpoint"] == "alarm":
        out["t"] = v["t"]
    for k in ("latency_ms", "stages_ms"):
        if k in v:
            out[k] = v[k]
    return out
