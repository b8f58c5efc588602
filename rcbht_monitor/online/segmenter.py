"""The segmenter core: wrench samples and state messages in, closed primitives and checkpoint
and prefix messages out.

Ordering. A state message marks the transition between the last wrench sample *published*
before it and the first one after. The segmenter keeps the newest ``reorder`` samples in a
queue before encoding them; when a state message arrives, the queued samples published before
it (by DDS source timestamp) are encoded first. So a state message that overtakes up to
``reorder`` samples on the way still lands exactly; a later one is applied late and its
checkpoint is flagged ``state-late``.
"""

from __future__ import annotations

import secrets
import time
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from rcbht_monitor.features.pattern import pattern_or_empty
from rcbht_monitor.features.prefix import ContactDetector
from rcbht_monitor.features.stream import EVAL_PERIOD
from rcbht_monitor.io.playback import Playback, playback_of
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.online.messages import PRIMITIVE_SCHEMA, Flags, primitive_dict, sent_wall
from rcbht_monitor.online.writers import Writers
from rcbht_monitor.taxonomy.config import TaxonomyConfig
from rcbht_monitor.taxonomy.encoder import (
    Encoder,
    EncoderInputError,
    label_segments,
)
from rcbht_monitor.taxonomy.resample import Resampler

HISTORY_SETTLE = 0.05  # s after the last latched-history message before it is applied
APPROACH_BUFFER = 20_000  # Approach samples kept for the failure-pattern features
MIN_TRIAL_SAMPLES = 50  # a checkpoint of a shorter trial so far is WARN `too-short`
MIN_TRIAL_SECONDS = 0.5  # (message time from its first sample), and never latches the alarm
STORM_STARTS = 10  # more trial starts than this within STORM_WINDOW s (wall) are a storm:
STORM_WINDOW = 2.0  # the too-short trials that end during it send no checkpoints at all
SPARSE_SHARE = 0.1  # more than this share of the steps between samples (at the task's
SPARSE_MIN = 5  # period) skipping a period, and at least SPARSE_MIN: `sparse-samples`


class Sample(NamedTuple):
    """A wrench sample waiting in the reorder queue."""

    source: int  # DDS source timestamp, ns (0: unknown)
    stamp: int  # header stamp, ns
    values: list[float]
    writer: int  # the writer key (:class:`Writers`)


class Announcement(NamedTuple):
    """A state or trial message waiting for the first sample published after it."""

    source: int  # DDS source timestamp, ns (0: unknown, applied at once)
    kind: str  # "state" or "trial"
    value: str
    arrived: float  # monotonic
    wall: float  # wall time of arrival
    writer: int


@dataclass
class _Trial:
    trial: str
    encoder: Encoder
    resampler: Resampler
    contact: ContactDetector  # first contact, on the samples at the task's period
    current: str | None = None
    pending: list[str] = field(default_factory=list)
    published: dict[str, int] = field(default_factory=dict)
    flags: Flags = field(default_factory=Flags)
    state_wall: float | None = None
    state_sent: float | None = None  # the state message's publication (wall), if known
    rejected: int = 0
    first_rejection: str = ""
    run: str = ""  # "<segmenter instance>-<n>-<token>": unique across segmenter restarts
    writer: int | None = None  # the wrench writer whose samples the trial takes
    state_writer: int | None = None  # the controller_state writer it follows
    stated: bool = False  # a state message started or moved this trial
    named: bool = False  # its name came on the trial topic (not generated)
    sparse: bool = False  # flagged sparse-samples
    next_eval_ns: int | None = None  # the next anytime grid time (ns from the first sample)
    eval_n: int = -1  # samples in the last anytime evaluation
    # the Approach samples, in arrays filled as they come (no list-to-array conversion on the
    # way of the Approach verdict)
    app_t: np.ndarray = field(default_factory=lambda: np.empty(APPROACH_BUFFER))
    app_w: np.ndarray = field(default_factory=lambda: np.empty((APPROACH_BUFFER, 6)))
    app_n: int = 0
    _pattern: tuple[int, list[float]] = (-1, [])
    _sent_pattern: list[float] | None = None

    def pattern(self) -> list[float]:
        """The failure-pattern features of the Approach samples (cached: they only change
        while Approach runs)."""
        n = self.app_n
        if self._pattern[0] != n:
            self._pattern = (n, pattern_or_empty(self.app_t[:n], self.app_w[:n]))
        return self._pattern[1]

    def new_pattern(self) -> list[float] | None:
        """The pattern features for a checkpoint message, or None when they are those the
        previous checkpoint of this trial run carried (hundreds of numbers, not sent
        again on the way of every later verdict)."""
        pattern = self.pattern()
        if pattern is self._sent_pattern:
            return None
        self._sent_pattern = pattern
        return pattern


class SegmenterCore:
    """Streams wrench samples and state messages into the encoder; emits closed primitives
    and a checkpoint message at the end of every state and of the trial.

    Samples and announcements (states, trial names) are merged by DDS source timestamp: an
    announcement takes effect once a sample published after it has arrived (samples of one
    writer arrive in order), or once no sample has arrived for ``hold`` s (the end of a
    stream); samples wait in a queue of ``reorder`` samples for announcements that arrive
    late. A state or trial message published before ``started_ns`` is latched history
    (:meth:`history`).

    Args:
        config: the task and threshold profile.
        reorder: samples held back for announcements that arrive late.
        hold: s without a later sample before an announcement is applied.
        eval_period: s of message time between anytime prefix messages (0: none).
        startup_hold: s after the start that samples wait for the latched history.
        started_ns: the node's start (wall, ns; 0: no message is history).

    Raises:
        ValueError: ``eval_period`` is negative.
    """

    def __init__(self, config: TaxonomyConfig, reorder: int = 4, hold: float = 0.05,
                 eval_period: float = EVAL_PERIOD, startup_hold: float = 0.0,
                 started_ns: int = 0) -> None:
        if eval_period < 0:
            raise ValueError(f"eval_period must be >= 0 (0: no anytime evaluation), got "
                             f"{eval_period}")
        self.config = config
        self.started_ns = started_ns
        self.reported: dict[str, int] = {}  # what :meth:`news` said so far, per counter
        self.states = config.task.states
        self.end_states = config.task.end_states
        # a state name matches the task's case-insensitively (a controller sending APPROACH)
        self._names = {n.lower(): n for n in (*self.states, *self.end_states)}
        self.unknown_states: dict[str, int] = {}  # names outside the task -> messages
        self.reorder = reorder
        self.hold = hold
        self.eval_ns = int(round(eval_period * 1e9))
        self.queue: deque[Sample] = deque()
        self.pending: list[Announcement] = []
        self.trial: _Trial | None = None
        self.trial_name: str | None = None
        self.count = 0
        self.instance = secrets.token_hex(4)  # tells restarts apart
        self.writers = {"wrench": Writers(), "state": Writers()}
        self.second_writer = {"wrench": 0, "state": 0}  # messages of another writer, dropped
        self.starts: deque[float] = deque()  # monotonic times of the recent trial starts
        self.storms = 0  # storms of trial starts seen
        self.storm_dropped = 0  # too-short trials ended in a storm: no checkpoints sent
        self.unstated_dropped = 0  # samples before a trial's first state: not a trial
        self.sparse_trials = 0  # trials flagged sparse-samples
        self.states_seen = False  # a state message of the task came (the controller sends them)
        self.rejected = 0
        self.accepted = 0  # samples taken into a trial (several may make one at the period)
        self.last_wall = time.monotonic()
        self.last_fed_source = 0
        self.end_source = 0  # source stamp of the last end/idle applied
        self.after_end = 0  # samples published before it that came after it was applied
        self.joined = False  # the next trial is a fragment (set from the latched history)
        self.lost = 0
        self.lost_reported = 0
        # samples wait (unencoded) until the first state or trial message, or this instant:
        # a node (re)started while a trial runs must not take its samples for a new trial
        # before the latched history says which trial and state they belong to
        self.hold_until = time.monotonic() + startup_hold if startup_hold > 0 else None
        self.hist_state: str | None = None
        self.hist_name: str | None = None
        self.hist_wall = 0.0
        self.live = False  # the start-up hold ended: latched history is old news from now on
        self.stale_history = 0  # history messages that came after it: ignored

    # ----------------------------------------------------------------------- input
    def wrench(self, stamp_ns: int, values: list[float], source_ns: int = 0,
               seq: int | None = None) -> list[dict]:
        """Take one WrenchStamped sample.

        Args:
            stamp_ns: its header stamp, ns.
            values: force x, y, z, torque x, y, z.
            source_ns: its DDS source timestamp, ns (0: unknown).
            seq: the publisher's sequence number (counts the samples lost on the way;
                None: unknown).

        Returns:
            The messages to send now (closed primitives, checkpoints, prefixes).
        """
        self.last_wall = time.monotonic()
        writer, lost = self.writers["wrench"].which(seq, source_ns)
        if self.trial is None or self.trial.writer in (None, writer):
            self.lost += lost  # per writer: another writer's numbers are not gaps
        if source_ns and source_ns < self.end_source:
            self.after_end += 1  # its trial has ended (after end_hold of quiet): dropped
            return []
        self.queue.append(Sample(source_ns, stamp_ns, values, writer))
        return self._drain()

    def state(self, name: str, source_ns: int = 0, seq: int | None = None) -> list[dict]:
        """Take one controller-state message.

        Args:
            name: a state of the task, or one that ends a trial.
            source_ns: its DDS source timestamp, ns (0: unknown, applied at once).
            seq: the publisher's sequence number (tells a second writer apart).

        Returns:
            The messages to send now.
        """
        if self._is_history(source_ns):
            return self.history("state", name)
        out = self._resume() if self.hold_until is not None else []  # live: in sync now
        writer = self.writers["state"].which(seq, source_ns)[0]
        return out + self._announce(source_ns, "state", self.state_name(name), writer)

    def state_name(self, name: str) -> str:
        """The task's name of a state message (matched without case and surrounding blanks;
        an unknown name comes back stripped, and is counted in :attr:`unknown_states`)."""
        key = name.strip()
        known = self._names.get(key.lower())
        if known is None:
            self.unknown_states[key] = self.unknown_states.get(key, 0) + 1
            return key
        return known

    def set_trial_name(self, name: str, source_ns: int = 0) -> list[dict]:
        """A new trial is announced (the player's ``rcbht/trial`` topic).

        Args:
            name: the trial's name ("": the next trial's is generated).
            source_ns: its DDS source timestamp, ns (0: unknown).

        Returns:
            The messages to send now.
        """
        if self._is_history(source_ns):
            return self.history("trial", name)
        out = self._resume() if self.hold_until is not None else []
        return out + self._announce(source_ns, "trial", name.strip())

    def _is_history(self, source_ns: int) -> bool:
        """Published before this segmenter started: a latched topic's history."""
        return bool(source_ns and self.started_ns and source_ns < self.started_ns)

    def news(self) -> list[tuple[str, int]]:
        """The counters that grew since the last call, with the growth: ``after_end``,
        ``second_writer:wrench``, ``second_writer:state``, ``storms``, ``sparse_trials``,
        ``stale_history`` (for the node's log and /diagnostics)."""
        now = {"after_end": self.after_end, "storms": self.storms,
               "sparse_trials": self.sparse_trials, "stale_history": self.stale_history,
               **{f"second_writer:{k}": n for k, n in self.second_writer.items()}}
        out = [(k, n - self.reported.get(k, 0)) for k, n in now.items()
               if n > self.reported.get(k, 0)]
        self.reported.update(now)
        return out

    def history(self, kind: str, value: str) -> list[dict]:
        """A latched ``state`` or ``trial`` message published before this node started: the
        trial and state that run now. The samples held since the start belong to them (a
        fragment: flagged ``joined-mid-trial``); applied ``HISTORY_SETTLE`` s after the last
        of them once both are known (a latched topic replays several), at the first live
        message, or when the start-up hold runs out. Once the hold has ended, a history message
        (a latched one that arrives late, e.g. in a storm of state messages) is ignored: the
        live messages have said what runs."""
        if self.live:
            self.stale_history += 1
            return []
        if kind == "state":
            self.hist_state = self.state_name(value)
        else:
            self.hist_name = value.strip() or None
        self.hist_wall = time.monotonic()  # several arrive in a burst: the last one counts
        if self.hold_until is None:
            return self._resume()
        return []

    def _resume(self) -> list[dict]:
        """End the start-up hold, applying the history (if any) before the held samples."""
        state, name = self.hist_state, self.hist_name
        self.live = self.live or self.hold_until is not None
        self.hold_until = None
        self.hist_state = self.hist_name = None
        running = state is not None and state not in self.end_states
        tr = self.trial
        if tr is not None:  # started before the history came: a fragment unless live
            if (running or name) and not tr.stated:
                tr.flags.add("joined-mid-trial")
            return self._drain()
        if name and state not in self.end_states:  # after an end: the finished trial's name
            self.trial_name = name
        self.joined = running or bool(name and state is None)
        if not running:
            return self._drain()
        # source 1: before every held sample, so the first of them starts this state
        return self._announce(1, "state", state)

    def awaiting_since(self) -> float | None:
        """When (monotonic) the oldest announcement still waiting for a later sample arrived,
        or None."""
        if not self.pending or self.hold_until is not None:
            return None
        return self.pending[0].arrived

    def _holding(self) -> bool:
        return self.hold_until is not None and time.monotonic() < self.hold_until

    def tick(self, timeout: float) -> list[dict]:
        """Call periodically: applies held announcements, ends a trial without samples.

        Args:
            timeout: s (wall) without a sample of the trial's writer that end it.

        Returns:
            The messages to send now.
        """
        out: list[dict] = []
        now = time.monotonic()
        if self.pending and now - max(self.last_wall, self.pending[0].arrived) > self.hold:
            out += self._drain(force=True)  # the stream went quiet: no later sample coming
        elif self.hold_until is not None and (not self._holding() or (
                self.hist_state and self.hist_name and now - self.hist_wall > HISTORY_SETTLE)):
            out += self._resume()  # the hold ran out, or the whole history has come
        tr = self.trial
        last = self.writers["wrench"].wall(tr.writer) if tr and tr.writer else self.last_wall
        if tr is not None and (tr.encoder.n or tr.resampler.count or tr.rejected) and \
                now - last > timeout:
            out += self.end("wrench timeout")  # no sample of the trial's writer
        if self.writers["wrench"].forget(timeout):  # their samples still queued are stale
            live = self.writers["wrench"].last
            self.queue = deque(q for q in self.queue if not q.writer or q.writer in live)
        return out

    def end(self, why: str, flush: bool = True, wall: float | None = None,
            sent: float | None = None) -> list[dict]:
        """End the trial: checkpoints of the running state and of the trial end.

        Args:
            why: the reason (``state <end state>``; any other flags the trial
                ``interrupted:<why>``).
            flush: encode the queued samples first.
            wall: when the ending message arrived (wall; None: now).
            sent: when it was published (wall), if known.

        Returns:
            The messages to send now.
        """
        out: list[dict] = []
        if flush:
            while self.queue:
                out += self._feed(*self.queue.popleft())
        tr = self.trial
        if tr is None:
            return out
        out += self._bins(tr.resampler.flush())
        if tr.pending:
            tr.flags.add("states-without-samples", ",".join(tr.pending))
        tr.state_wall, tr.state_sent = wall or time.time(), sent
        if tr.stated and why not in (f"state {s}" for s in self.end_states):
            tr.flags.add("interrupted", why)  # no end message: the last state is cut
        if tr.encoder.n and self._storming() and self._too_short():
            self.storm_dropped += 1  # a fragment of a storm: no verdicts at all
        elif tr.encoder.n:
            tr.encoder.finished = True
            out += self._closed()
            if tr.current is not None:
                out.append(self._checkpoint(tr.current, final=True))
            out.append(self._checkpoint("end", final=True, why=why))
        self.trial = None
        return out

    # ---------------------------------------------------------------- ordering
    def _announce(self, source_ns: int, kind: str, value: str, writer: int = 0) -> list[dict]:
        item = Announcement(source_ns, kind, value, time.monotonic(), time.time(), writer)
        k = len(self.pending)
        while k and source_ns and self.pending[k - 1].source > source_ns:
            k -= 1
        self.pending.insert(k, item)
        return self._drain()

    def _drain(self, force: bool = False) -> list[dict]:
        if self.hold_until is not None and not self._holding():
            return self._resume()  # the start-up hold ran out (with or without history)
        out: list[dict] = []
        while self.pending:
            src = self.pending[0].source
            while self.queue and (not src or self.queue[0].source <= src):
                out += self._feed(*self.queue.popleft())
            seen_later = bool(self.queue) or self.last_fed_source > src
            if not (src == 0 or seen_later or force):
                return out
            _, kind, value, _, wall, writer = self.pending.pop(0)  # an Announcement
            late = bool(src) and self.last_fed_source > src
            if kind == "state" and self._foreign_state(writer):
                continue
            if kind == "state" and value in self.end_states:
                self.end_source = max(self.end_source, src)
            out += self._apply(kind, value, late, wall, sent_wall(src, wall))
            if kind == "state" and self.trial is not None and not self.trial.state_writer:
                self.trial.state_writer = writer
        while len(self.queue) > self.reorder and not self._holding():
            out += self._feed(*self.queue.popleft())
        return out

    def _apply(self, kind: str, value: str, late: bool, wall: float,
               sent: float | None = None) -> list[dict]:
        """Apply an announcement; ``wall`` is when it arrived, ``sent`` when it was published
        (the latency reference, when known)."""
        if kind == "trial":
            return self._new_trial_name(value)
        if value in self.end_states or value in self.states:
            self.states_seen = True
        if value in self.end_states:
            return self.end(f"state {value}", flush=False, wall=wall, sent=sent)
        tr = self.trial
        if value not in self.states:
            if tr:
                tr.flags.add("unknown-state", value)
            return []
        out: list[dict] = []
        first = self.states[0]
        if value == first and tr is not None and first in (tr.current, *tr.pending):
            if tr.stated or late:  # a republished state, same trial (or its own, late)
                tr.flags.add("state-late" if not tr.stated else "repeated-state", value)
                tr.stated = True
                return out
            # samples with no state before the first state: not of this trial (e.g. a sensor
            # that streams between trials); the trial starts now, under the fragment's name
            out += self._drop_unstated()
            tr = None
        if value == self.states[0] and tr is not None and tr.current is not None:
            if late:
                tr.flags.add("state-late", value)  # the start of this very trial
                return out
            out += self.end(f"{value} restarts", flush=False)
            tr = None
        if tr is None:
            out += self._start()
            tr = self.trial
        last = tr.pending[-1] if tr.pending else tr.current
        if value == last:
            tr.flags.add("repeated-state", value)
            return out
        if late:
            tr.flags.add("state-late", value)
        out += self._bins(tr.resampler.break_bin())  # the old state's last samples
        tr.stated = True
        tr.state_wall, tr.state_sent = wall, sent
        if tr.current is not None and not tr.pending:
            out.append(self._checkpoint(tr.current, final=False))
        tr.pending.append(value)
        return out

    def _drop_unstated(self) -> list[dict]:
        """End the running trial, which no state message started, with no checkpoints: its
        samples came before the first state or the next trial's name of a controller that
        sends states (a sensor streaming between trials). An announced trial name passes to
        the trial the state starts."""
        tr = self.trial
        self.unstated_dropped += 1
        if tr.named and self.trial_name is None:
            self.trial_name = tr.trial
        self.trial = None
        return []

    def _foreign_state(self, writer: int) -> bool:
        """A state message of another writer than the running trial's: flagged, ignored."""
        tr = self.trial
        if tr is None or not writer or tr.state_writer in (None, 0, writer):
            return False  # 0: a message without a sequence number (the latched history)
        self.second_writer["state"] += 1
        if not tr.flags.has("second-writer"):
            tr.flags.add("second-writer", "controller_state")
        return True

    def _storming(self) -> bool:
        """More than STORM_STARTS trial starts within the last STORM_WINDOW s."""
        now = time.monotonic()
        while self.starts and now - self.starts[0] > STORM_WINDOW:
            self.starts.popleft()
        return len(self.starts) > STORM_STARTS

    def _too_short(self) -> str:
        """Why the running trial so far is too short for a confident verdict ("" if not)."""
        enc = self.trial.encoder
        span = enc.t_last - enc.t_first if enc.n else 0.0
        if enc.n < MIN_TRIAL_SAMPLES or span < MIN_TRIAL_SECONDS:
            return f"too-short:{enc.n} samples, {span:.3f} s"
        return ""

    def _new_trial_name(self, name: str) -> list[dict]:
        tr = self.trial
        out: list[dict] = []
        if not name:  # an empty name: the next trial's is generated; a running trial goes on
            return out
        if tr is not None and tr.resampler.base is None and not tr.published and \
                not tr.rejected:  # no sample yet: nothing was sent under the old name
            tr.trial, tr.named = name, True
            tr.state_writer = None  # the named trial's states may come from another writer
            # what the state messages before the name said was of the unnamed fragment
            tr.flags.keep_only("joined-mid-trial")
            return [self._start_msg()]
        if tr is not None and not tr.stated and self.states_seen:
            out += self._drop_unstated()  # samples between trials: not a trial of its own
        elif tr is not None:
            out += self.end("next trial announced", flush=False)
        self.trial_name = name or None
        return out

    # -------------------------------------------------------------------- internals
    def _start(self) -> list[dict]:
        joined, self.joined = self.joined, False
        self.count += 1
        storming = self._storming()
        self.starts.append(time.monotonic())
        if self._storming() and not storming:
            self.storms += 1
        name = self.trial_name or f"trial-{self.count}"
        named, self.trial_name = self.trial_name is not None, None
        period = int(round(self.config.task.sample_period * 1e9))
        task = self.config.task
        self.trial = _Trial(name, Encoder(self.config), Resampler(period),
                            ContactDetector(task.contact_force, task.sample_period),
                            run=f"{self.instance}-{self.count}-{secrets.token_hex(4)}",
                            named=named)
        if joined:  # the node came up while a trial ran (latched history seen)
            self.trial.flags.add("joined-mid-trial")
        return [self._start_msg()]

    def _start_msg(self) -> dict:
        return {"schema": PRIMITIVE_SCHEMA, "kind": "trial_start", "trial": self.trial.trial,
                "run": self.trial.run, "profile": self.config.profile.name}

    def _feed(self, source_ns: int, stamp_ns: int, values: list[float], writer: int = 0
              ) -> list[dict]:
        """One sample, in publication order: into the resampler; the bins it closes into the
        encoder. A second writer's samples are never encoded."""
        out: list[dict] = []
        if self.trial is None:
            out += self._start()
        tr = self.trial
        if tr.writer and writer and writer != tr.writer:  # a second writer: never encoded
            self.second_writer["wrench"] += 1
            if not tr.flags.has("second-writer"):
                tr.flags.add("second-writer", "wrench")
            return out
        try:
            bins = tr.resampler.push(stamp_ns, values)
        except EncoderInputError as exc:
            self._rejected(exc)
            return out
        tr.writer = tr.writer or writer  # the writer of the first accepted sample
        self.accepted += 1
        self.last_fed_source = max(self.last_fed_source, source_ns)
        return out + self._bins(bins)

    def _rejected(self, exc: EncoderInputError) -> None:
        tr = self.trial
        self.rejected += 1
        tr.rejected += 1
        if tr.rejected == 1:
            tr.first_rejection = str(exc)

    def _bins(self, bins: list[tuple[int, list[float]]]) -> list[dict]:
        out: list[dict] = []
        for stamp_ns, values in bins:
            out += self._encode(stamp_ns, values)
        return out

    def _encode(self, stamp_ns: int, values: list[float]) -> list[dict]:
        """One sample at the task's period into the encoder: the states pending start with
        it; the primitives it closes and the anytime evaluations due go out."""
        out: list[dict] = []
        tr = self.trial
        t0 = tr.resampler.base or 0  # the first accepted sample is 0, as offline
        t = (stamp_ns - t0) / 1e9
        try:
            tr.encoder.validate(t, values)  # before any state is pinned to this sample
            out += self._prefixes_due(stamp_ns - t0)
            if tr.pending:  # states that start with this sample
                for name in tr.pending[:-1]:
                    tr.encoder.push_state(name, t)
                    out.append(self._checkpoint(name, final=False))
                tr.encoder.push_state(tr.pending[-1], t)
                tr.current = tr.pending[-1]
                tr.pending = []
            elif tr.current is None:
                tr.encoder.push_state(self.states[0], t)
                tr.current = self.states[0]
            tr.encoder.push(t, values)
            tr.contact.push(t, values)
            if tr.current == self.states[0] and tr.app_n < APPROACH_BUFFER:
                tr.app_t[tr.app_n] = t
                tr.app_w[tr.app_n] = values
                tr.app_n += 1
        except EncoderInputError as exc:
            self._rejected(exc)
            return out
        out += self._closed()
        if stamp_ns - t0 == tr.next_eval_ns:  # a grid time on this very sample
            out.append(self._prefix())
        return out

    def _prefixes_due(self, t_ns: int) -> list[dict]:
        """Anytime evaluations whose grid time lies before this sample (the rule of
        :func:`~rcbht_monitor.features.stream.grid_prefixes`: grid ``t0 + j * eval_period``,
        at most one evaluation of the same samples: a gap of an hour costs one message)."""
        tr = self.trial
        if not self.eval_ns:
            return []
        if tr.next_eval_ns is None:
            tr.next_eval_ns = t_ns + self.eval_ns
        out = []
        while tr.next_eval_ns < t_ns and tr.encoder.n:
            if tr.encoder.n != tr.eval_n:
                out.append(self._prefix())
            else:  # the same samples as the last evaluation: no grid time before this sample
                steps = -(-(t_ns - tr.next_eval_ns) // self.eval_ns)
                tr.next_eval_ns += steps * self.eval_ns
        return out

    def _prefix(self) -> dict:
        """A prefix message: the encoder's state for an anytime evaluation at the grid time,
        and the first contact detected on the samples up to it (None: none yet)."""
        tr = self.trial
        msg = {**self._payload(), "kind": "prefix", "t": tr.next_eval_ns / 1e9,
               "eval_period": self.eval_ns / 1e9, "contact": tr.contact.contact,
               "wall": time.time()}
        tr.next_eval_ns += self.eval_ns
        tr.eval_n = tr.encoder.n
        return msg

    def _closed(self) -> list[dict]:
        tr = self.trial
        out = []
        thr = None
        for ax, n in tr.encoder.closed_count().items():
            done = tr.published.get(ax, 0)
            if n <= done:
                continue
            thr = thr or tr.encoder.thresholds()
            rows = label_segments({ax: tr.encoder.closed_segments(ax)[done:n]}, thr,
                                  float(self.config.prim["tie_tolerance"]))[ax]
            for k, p in enumerate(rows):
                out.append({"schema": PRIMITIVE_SCHEMA, "kind": "primitive", "trial": tr.trial,
                            "run": tr.run, "axis": ax, "index": done + k, "label": p.label,
                            "state": tr.current, **primitive_dict(p)})
            tr.published[ax] = n
        return out

    def _payload(self) -> dict:
        """What the composer needs to rebuild every layer of the trial so far."""
        tr = self.trial
        if self.lost > self.lost_reported:
            tr.flags.count("samples-lost", self.lost - self.lost_reported)
            self.lost_reported = self.lost
        rejected = ([f"sample-rejected:{tr.rejected} (first: {tr.first_rejection})"]
                    if tr.rejected else [])
        if tr.encoder.n < 2:
            rejected.append(f"too-few-samples:{tr.encoder.n}")  # no line can be fitted
        if not tr.stated:  # the whole stream taken as the first state: no confident verdict
            rejected.append("no-states")
        sparse = tr.resampler.gaps
        if sparse >= SPARSE_MIN and sparse > SPARSE_SHARE * tr.encoder.n:
            if not tr.sparse:
                tr.sparse, self.sparse_trials = True, self.sparse_trials + 1
            rejected.append(f"sparse-samples:{sparse} of {tr.encoder.n} steps skip a period of "
                            f"{self.config.task.sample_period * 1e3:g} ms")
        enc = tr.encoder
        opened = enc.open_segments()
        return {"schema": PRIMITIVE_SCHEMA, "trial": tr.trial, "run": tr.run,
                "profile": self.config.profile.name, "task": self.config.task.tag,
                "states": [list(s) for s in enc.states], "n_samples": enc.n,
                "t_first": enc.t_first if enc.n else 0.0, "t_last": enc.t_last if enc.n else 0.0,
                "thresholds": {ax: list(v) for ax, v in enc.thresholds().items()},
                "n_closed": enc.closed_count(),
                "open": {ax: (primitive_dict(p) if p else None) for ax, p in opened.items()},
                "flags": tr.flags.render() + rejected, "final": enc.finished}

    def _checkpoint(self, name: str, final: bool, why: str = "") -> dict:
        tr = self.trial
        payload = self._payload()
        short = self._too_short()
        if short:
            payload["flags"].append(short)
        return {**payload, "kind": "checkpoint", "checkpoint": name, "final": final,
                "why": why, "pattern": tr.new_pattern(), "state_wall": tr.state_wall,
                "state_sent": tr.state_sent,
                "rejected": self.rejected, "wall": time.time()}


def segmenter_messages(trial: Trial | Playback, cfg: TaxonomyConfig,
                       eval_period: float = 0.0) -> list[dict]:
    """What the segmenter core sends for a trial played as the wrench player plays it.

    Args:
        trial: the trial, or its :class:`~rcbht_monitor.io.playback.Playback` (states just
            before their first sample, ``end`` after the last).
        cfg: the task and threshold profile.
        eval_period: s of message time between anytime prefix messages (0: none).

    Returns:
        The messages, as the JSON that crosses DDS gives them back.
    """
    import json

    play = trial if isinstance(trial, Playback) else playback_of(trial)
    seg = SegmenterCore(cfg, eval_period=eval_period)
    seg.set_trial_name(play.trial_id)
    out: list[dict] = []
    for k, names in play.events():
        for name in names:
            out += seg.state(name, 2 * k + 1)
        out += seg.wrench(round(float(play.t[k]) * 1e9), play.wrench[k].tolist(), 2 * k + 2)
    out += seg.state(cfg.task.end_states[0])
    return [json.loads(json.dumps(m)) for m in out]
