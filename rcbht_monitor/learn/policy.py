"""The alarm rules: the latch rule of a checkpoint verdict (:func:`checkpoint_alarms`, the
one every caller uses: the monitor core, the operator protocol, the bundle scores), the anytime
alarm policies, and how they are chosen on training trials. numpy only.

**The shipped policy** (:class:`ContactStatePolicy`, chosen by
:func:`choose_contact_policy`): alarm at a grid evaluation only once first contact has been
detected by its grid time (:class:`~rcbht_monitor.features.prefix.ContactDetector`, causal:
the 50 ms moving mean of |F| over the samples up to the grid time), when ``p_failure`` has
reached the threshold of the current state for ``k`` such gated evaluations in a row, at most
once per trial. So it never alarms before contact. The first state of the task (HIRO:
Approach, where most failures end) has its own threshold; every later state shares one.
Chosen on the training trials' out-of-fold ``p``: per ``k`` in ``K_CHOICES``, each threshold
is the smallest with no training success alarming among the gated evaluations it governs,
plus ``MARGIN_LOGIT`` in logit space (floor 0.5, cap 1 - 1e-6); then the ``k`` that alarms
most training failures, ties broken by the earlier median alarm, then the smaller k.

**The novelty gate** (``novelty_gate``, a :class:`~rcbht_monitor.learn.uncertainty.PrefixNovelty`
fitted on the training trials' prefix rows at or after contact): an evaluation that would
count (contact seen, ``p`` at the state's threshold) but whose prefix row is novel (its
novelty above the gate's threshold) does not count, and breaks a run of ``k``: a prefix
unlike every training trial's never raises the alarm, as a novel checkpoint input is
``uncertain`` and never latches. The novelty is computed only for evaluations that would
count (the others cannot alarm anyway).

Online, :meth:`ContactStatePolicy.start` gives a per-trial :class:`ContactAlarmState`:
``step(p, state_index, contact_seen, x)`` once per grid evaluation (``x``: the prefix
feature row, for the gate); offline, :meth:`ContactStatePolicy.first_alarm` runs that same
state over a trial's sequences.

**The ungated policy** (:class:`AlarmPolicy`, :func:`choose_policy`; a comparison in
``rcbht evaluate`` only): ``p_failure >= threshold`` for ``k`` consecutive evaluations,
contact or not; for each ``k`` the smallest threshold giving at most
``floor(FA_TOLERANCE * n)`` false alarms on the ``n`` training successes (default 0), plus
the margin, then the k alarming most training failures (how one atypical training success
pins it: docs/anytime.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rcbht_monitor.learn.uncertainty import PrefixNovelty

# input flags on which no decision raises the alarm: too little of the trial, no controller
# state ever (the whole stream taken as the first state), or samples sparser than the task's
# period (the taxonomy's windows span more time than its constants assume)
NO_ALARM_FLAGS = ("too-short", "no-states", "sparse-samples")


def may_alarm(flags: Sequence[str] = ()) -> bool:
    """Whether a decision on input with these flags may raise the alarm."""
    return not any(f.startswith(NO_ALARM_FLAGS) for f in flags)


def checkpoint_alarms(outcome: str, flags: Sequence[str] = ()) -> bool:
    """The latch rule: a checkpoint verdict raises the trial's alarm when its outcome is a
    confident ``failure`` (``uncertain`` never does) on input that may alarm
    (:func:`may_alarm`)."""
    return outcome == "failure" and may_alarm(flags)


@dataclass(frozen=True)
class AlarmPolicy:
    """Alarm when ``p_failure >= threshold`` for ``k`` consecutive grid evaluations."""

    threshold: float = 0.9
    k: int = 3

    def first_alarm(self, p: Sequence[float]) -> int | None:
        """Index of the evaluation at which the (single) alarm fires, or None."""
        run = 0
        for j, v in enumerate(p):
            run = run + 1 if v >= self.threshold else 0
            if run >= self.k:
                return j
        return None

    def start(self) -> AlarmState:
        """A fresh per-trial policy state for online stepping."""
        return AlarmState(self)

    def to_dict(self) -> dict:
        return {"threshold": self.threshold, "k": self.k}


@dataclass
class AlarmState:
    """Online policy state of one trial: ``step(p)`` once per grid evaluation."""

    policy: AlarmPolicy
    run: int = 0
    steps: int = 0
    fired: bool = False
    fired_at: int | None = None

    def step(self, p: float) -> bool:
        """Feed the next ``p_failure``; True exactly once, at the evaluation that alarms."""
        self.steps += 1
        if self.fired:
            return False
        self.run = self.run + 1 if p >= self.policy.threshold else 0
        if self.run >= self.policy.k:
            self.fired, self.fired_at = True, self.steps - 1
            return True
        return False


K_CHOICES = (1, 2, 3, 5)
MARGIN_LOGIT = 0.5
THRESHOLD_CAP = 1 - 1e-6
FA_TOLERANCE = 0.0  # 1 / 20: more failures alarmed, more false alarms (docstring)


def _run_stat(p: np.ndarray, k: int) -> float:
    """max over windows of k consecutive values of their min (-inf when fewer than k)."""
    if len(p) < k:
        return -math.inf
    if k == 1:
        return float(p.max())
    win = np.lib.stride_tricks.sliding_window_view(p, k)
    return float(win.min(axis=1).max())


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1 - 1e-12)
    return math.log(p / (1 - p))


def choose_policy(success_p: Sequence[np.ndarray], failure_p: Sequence[np.ndarray],
                  failure_times: Sequence[np.ndarray], ks: Sequence[int] = K_CHOICES,
                  margin: float = MARGIN_LOGIT, tolerance: float | None = None
                  ) -> tuple[AlarmPolicy, list[dict]]:
    """The ungated policy from (out-of-fold) training p sequences.

    Args:
        success_p, failure_p: each training success's and failure's p sequence.
        failure_times: each failure's grid times (for its alarm time).
        ks: the candidate ``k``.
        margin: added to each threshold, in logit.
        tolerance: share of training successes allowed to alarm (``floor(tolerance * n)``
            of them; None: ``FA_TOLERANCE``; 0: none).

    Returns:
        The policy and the table of candidates.
    """
    tolerance = FA_TOLERANCE if tolerance is None else tolerance
    allowed = int(math.floor(tolerance * len(success_p) + 1e-9))
    rows = []
    for k in ks:
        stats = sorted((_run_stat(np.asarray(p), k) for p in success_p), reverse=True)
        top = stats[allowed] if len(stats) > allowed else 0.0
        top = max(top, 0.5)
        thr = min(THRESHOLD_CAP, max(0.5, 1 / (1 + math.exp(-(_logit(top) + margin)))))
        pol = AlarmPolicy(thr, k)
        delays = []
        for p, t in zip(failure_p, failure_times):
            j = pol.first_alarm(p)
            delays.append(t[j] - t[0] if j is not None else math.inf)
        alarmed = float(np.mean(np.isfinite(delays))) if delays else 0.0
        med = float(np.median(delays)) if delays else math.inf
        rows.append({"k": k, "threshold": thr, "alarmed": alarmed, "median_delay": med})
    best = min(rows, key=lambda r: (-round(r["alarmed"], 9), r["median_delay"], r["k"]))
    return AlarmPolicy(best["threshold"], best["k"]), rows


# --------------------------------------------------------------------- contact-gated

POLICY_KIND = "contact-state"  # the ``kind`` of the shipped policy in a bundle


@dataclass(frozen=True)
class ContactStatePolicy:
    """Alarm after first contact when ``p >= first`` (the task's first state) or ``p >=
    later`` (any later state) for ``k`` gated evaluations in a row, none of them novel to
    ``novelty_gate`` (None: no novelty gate) (module doc)."""

    first: float
    later: float
    k: int = 1
    novelty_gate: PrefixNovelty | None = field(default=None, compare=False, repr=False)

    def threshold(self, state_index: int) -> float:
        """The threshold that governs an evaluation in the state of index ``state_index``."""
        return self.first if state_index == 0 else self.later

    def start(self) -> ContactAlarmState:
        """A fresh per-trial policy state for online stepping."""
        return ContactAlarmState(self)

    def first_alarm(self, p: Sequence[float], state: Sequence[int],
                    contact_seen: Sequence[bool], X: np.ndarray | None = None,
                    novelty: Sequence[float] | None = None) -> int | None:
        """The online state stepped over a trial's sequences.

        Args:
            p, state, contact_seen: per evaluation, as :meth:`ContactAlarmState.step` takes
                them.
            X: the prefix feature rows, for the gate.
            novelty: their novelty scores instead (e.g. leave-one-trial-out ones of a
                training trial).

        Returns:
            The index of the evaluation at which the (single) alarm fires, or None.
        """
        st = self.start()
        for j, (v, s, c) in enumerate(zip(p, state, contact_seen)):
            x = None if X is None else X[j]
            if st.step(float(v), int(s), bool(c), x,
                       None if novelty is None else float(novelty[j])):
                return j
        return None

    def first_alarm_table(self, tb, p: Sequence[float]) -> int | None:
        """:meth:`first_alarm` of a prefix table (anything with ``times``, ``state``,
        ``contact`` and ``X``) and its ``p``."""
        return self.first_alarm(p, tb.state, contact_seen(tb.times, tb.contact), tb.X)

    def to_dict(self) -> dict:
        return {"kind": POLICY_KIND, "threshold_first_state": self.first,
                "threshold_later": self.later, "k": self.k, "gate": "contact",
                "novelty_threshold": None if self.novelty_gate is None
                else self.novelty_gate.threshold}

    @classmethod
    def from_dict(cls, d: dict) -> ContactStatePolicy:
        """From :meth:`to_dict`'s fields (``ValueError`` naming a missing or bad one)."""
        if not isinstance(d, dict) or d.get("kind") != POLICY_KIND:
            found = d.get("kind") if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"parameter 'policy' must be of kind {POLICY_KIND!r} (found "
                             f"{found!r})")
        k = d.get("k")
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"parameter 'policy.k' is {k!r}, an integer >= 1 expected")
        thr = []
        for name in ("threshold_first_state", "threshold_later"):
            v = d.get(name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
                raise ValueError(f"parameter 'policy.{name}' is {v!r}, a number in [0, 1] "
                                 "expected")
            thr.append(float(v))
        return cls(thr[0], thr[1], k)


@dataclass
class ContactAlarmState:
    """Online state of one trial under a :class:`ContactStatePolicy`."""

    policy: ContactStatePolicy
    run: int = 0
    steps: int = 0
    fired: bool = False
    fired_at: int | None = None
    novelty: float | None = None  # the last evaluation's prefix novelty, when computed

    def step(self, p: float, state_index: int, contact_seen: bool,
             x: np.ndarray | None = None, novelty: float | None = None) -> bool:
        """Feed the next evaluation.

        Args:
            p: its ``p_failure``.
            state_index: the index of the state it is in.
            contact_seen: whether first contact was detected by its grid time.
            x: its prefix feature row, for a novelty gate.
            novelty: its novelty score instead of ``x``.

        Returns:
            True exactly once, at the evaluation that alarms; :attr:`novelty` is then the
            score when the gate computed one.
        """
        self.steps += 1
        self.novelty = None
        if self.fired:
            return False
        hit = contact_seen and p >= self.policy.threshold(state_index)
        gate = self.policy.novelty_gate
        if hit and gate is not None:
            if novelty is None and x is None:
                raise ValueError("a novelty-gated policy needs the prefix feature row")
            self.novelty = gate.score(x) if novelty is None else novelty
            hit = not gate.novel(self.novelty)
        self.run = self.run + 1 if hit else 0
        if self.run >= self.policy.k:
            self.fired, self.fired_at = True, self.steps - 1
            return True
        return False


def contact_seen(times: np.ndarray, contact: float | None) -> np.ndarray:
    """Per grid time, whether first contact (a sample time, or None) was detected by then
    (compared in integer ns, as the online monitor's message times)."""
    times = np.asarray(times, float)
    if contact is None:
        return np.zeros(len(times), bool)
    return np.round(times * 1e9).astype(np.int64) >= int(round(contact * 1e9))


def _threshold(stats: Sequence[float], margin: float) -> float:
    top = max(max(stats, default=0.5), 0.5)
    return min(THRESHOLD_CAP, max(0.5, 1 / (1 + math.exp(-(_logit(top) + margin)))))


def _masked(tb, p: np.ndarray, first: bool) -> np.ndarray:
    """``p`` where the threshold of the first state (or of the later ones) governs a gated
    evaluation, else 0."""
    state = np.asarray(tb.state)
    keep = contact_seen(tb.times, tb.contact) & ((state == 0) if first else (state != 0))
    return np.where(keep, np.asarray(p, float), 0.0)


def choose_contact_policy(tables: Sequence, p: Sequence[np.ndarray],
                          ks: Sequence[int] = K_CHOICES, margin: float = MARGIN_LOGIT
                          ) -> tuple[ContactStatePolicy, list[dict]]:
    """The contact-gated, per-state policy (module doc) from training trials.

    Args:
        tables: the training prefix tables (``label``, ``times``, ``state``, ``contact``,
            ``t0``).
        p: their out-of-fold p sequences.
        ks: the candidate ``k``.
        margin: added to each threshold, in logit.

    Returns:
        The policy and the table of candidates, one per ``k``.
    """
    succ = [(tb, q) for tb, q in zip(tables, p) if tb.label == 0]
    fail = [(tb, q) for tb, q in zip(tables, p) if tb.label == 1]
    rows, best, key = [], None, None
    for k in ks:
        pol = ContactStatePolicy(
            _threshold([_run_stat(_masked(tb, q, True), k) for tb, q in succ], margin),
            _threshold([_run_stat(_masked(tb, q, False), k) for tb, q in succ], margin), k)
        delays = []
        for tb, q in fail:
            j = pol.first_alarm_table(tb, q)
            delays.append(tb.times[j] - tb.t0 if j is not None else math.inf)
        alarmed = float(np.mean(np.isfinite(delays))) if delays else 0.0
        med = float(np.median(delays)) if delays else math.inf
        rows.append({**pol.to_dict(), "alarmed": alarmed, "median_delay": med})
        rank = (-alarmed, med, k)
        if key is None or rank < key:
            best, key = pol, rank
    assert best is not None
    return best, rows
