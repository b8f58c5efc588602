"""The logic of the online nodes, free of ROS: segmenter, composer and monitor cores.

Messages between them are plain dicts (sent as JSON in ``std_msgs/String``), schemas in
docs/messages.md. The nodes only convert ROS messages to calls of these classes.

Ordering. A state message marks the transition between the last wrench sample *published*
before it and the first one after. The segmenter keeps the newest ``reorder`` samples in a
queue before encoding them; when a state message arrives, the queued samples published before
it (by DDS source timestamp) are encoded first. So a state message that overtakes up to
``reorder`` samples on the way still lands exactly; a later one is applied late and its
checkpoint is flagged ``state-late``.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .model import ModelBundle, alarm_record, checkpoint_summary
from .pattern_features import pattern_or_empty
from .prefix import EVAL_PERIOD, AlarmState, PrefixScorer, current_state, prefix_features
from .taxonomy.config import TaxonomyConfig
from .taxonomy.encoder import (
    STATES,
    Encoder,
    EncoderInputError,
    build_encoding,
    label_segments,
)
from .taxonomy.primitives import Primitive
from .taxonomy.settled import SettledAxis

PRIMITIVE_SCHEMA = "rcbht.primitive/2"
SUMMARY_SCHEMA = "rcbht.state_summary/2"
PREFIX_SCHEMA = "rcbht.prefix/1"
P_FAILURE_SCHEMA = "rcbht.p_failure/1"
END_STATES = ("end", "idle")
HISTORY_SETTLE = 0.05  # s after the last latched-history message before it is applied
SETTLE_EVERY = 8  # closed primitives of an axis between two settle() calls
APPROACH_BUFFER = 20_000  # Approach samples kept for the failure-pattern features
STAGES = ("to_segmenter", "segmenter", "to_composer", "composer", "to_monitor", "monitor")
SENT_PLAUSIBLE = 5.0  # s: a source timestamp older than this (or in the future) is a skewed clock
INCOMPLETE = ("state-late", "samples-lost", "sample-rejected", "joined-mid-trial",
              "primitives-missing", "profile-mismatch", "too-few-samples", "interrupted")


def _walls(sent: float | None, start: float | None, emitted: float | None, received: float
           ) -> list[float] | None:
    """The wall stamps of a summary's or prefix-features' way so far: the state message's
    publication (its DDS source timestamp; its arrival when unknown) and arrival at the
    segmenter (for a prefix: both its emission), the checkpoint's emission, its arrival at
    the composer, and now (the composer's answer is built)."""
    if not (start and emitted):
        return None  # a segmenter that does not stamp its messages
    return [sent or start, start, emitted, received, time.time()]


def sent_wall(source_ns: int, arrived: float) -> float | None:
    """The wall time a message was published, from its DDS source timestamp (None when
    unknown or implausible: the publisher's clock is not this machine's)."""
    sent = source_ns / 1e9
    return sent if source_ns and 0.0 <= arrived - sent < SENT_PLAUSIBLE else None


def latency_stages(walls: list[float] | None, received: float, now: float
                   ) -> dict[str, float] | None:
    """Milliseconds per stage (:data:`STAGES`) from a message's ``walls`` plus its arrival at
    the monitor and the verdict time; they add up to ``latency_ms``."""
    if not walls or len(walls) != len(STAGES) - 1:
        return None
    marks = [*walls, received, now]
    return {name: round(1000 * (b - a), 3) for name, a, b in zip(STAGES, marks, marks[1:])}


def _timed(out: dict[str, Any], start: float | None, walls: list[float] | None,
           received: float) -> None:
    """Add ``latency_ms`` (wall time since the first of the ``walls``, else since ``start``)
    and ``stages_ms`` to a verdict, now."""
    now = time.time()
    start = walls[0] if walls else start
    if start:
        out["latency_ms"] = round(1000 * (now - start), 3)
    stages = latency_stages(walls, received, now)
    if stages:
        out["stages_ms"] = stages


def _prim_dict(p: Primitive) -> dict[str, float]:
    return {"t_start": p.t_start, "t_end": p.t_end, "gradient": p.gradient, "avg": p.avg,
            "max": p.max, "min": p.min}


def _prim(d: dict[str, Any]) -> Primitive:
    return Primitive(d["avg"], d["max"], d["min"], d["t_start"], d["t_end"], d["gradient"])


@dataclass
class _Trial:
    trial: str
    encoder: Encoder
    t0_ns: int | None = None
    current: str | None = None
    pending: list[str] = field(default_factory=list)
    published: dict[str, int] = field(default_factory=dict)
    flags: list[str] = field(default_factory=list)
    state_wall: float | None = None
    state_sent: float | None = None  # the state message's publication (wall), if known
    rejected: int = 0
    first_rejection: str = ""
    run: str = ""  # "<segmenter instance>-<n>": unique across segmenter restarts
    stated: bool = False  # a state message started or moved this trial
    next_eval_ns: int | None = None  # the next anytime grid time (ns from the first sample)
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
        previous checkpoint of this trial run carried (601 numbers, 13 kB of JSON, not sent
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
    stream); samples
    wait in a queue of ``reorder`` samples for announcements that arrive late.
    """

    def __init__(self, config: TaxonomyConfig, reorder: int = 4, hold: float = 0.05,
                 eval_period: float = EVAL_PERIOD, startup_hold: float = 0.0) -> None:
        if eval_period < 0:
            raise ValueError(f"eval_period must be >= 0 (0: no anytime evaluation), got "
                             f"{eval_period}")
        self.config = config
        self.reorder = reorder
        self.hold = hold
        self.eval_ns = int(round(eval_period * 1e9))
        self.queue: deque[tuple[int, int, list[float]]] = deque()
        self.pending: list[tuple[int, str, str, float, float]] = []
        self.trial: _Trial | None = None
        self.trial_name: str | None = None
        self.count = 0
        self.instance = format(time.time_ns() & 0xFFFFFFFF, "08x")  # tells restarts apart
        self.rejected = 0
        self.last_wall = time.monotonic()
        self.last_fed_source = 0
        self.end_source = 0  # source stamp of the last end/idle applied
        self.after_end = 0  # samples published before it that came after it was applied
        self.last_seq: int | None = None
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

    # ----------------------------------------------------------------------- input
    def wrench(self, stamp_ns: int, values: list[float], source_ns: int = 0,
               seq: int | None = None) -> list[dict]:
        """One WrenchStamped sample (stamp in ns; ``seq``: the publisher's sequence number,
        used to count samples lost on the way)."""
        self.last_wall = time.monotonic()
        if seq is not None:
            if self.last_seq is not None and seq > self.last_seq + 1:
                self.lost += seq - self.last_seq - 1
            self.last_seq = seq
        if source_ns and source_ns < self.end_source:
            self.after_end += 1  # its trial has ended (after end_hold of quiet): dropped
            return []
        self.queue.append((source_ns, stamp_ns, values))
        return self._drain()

    def state(self, name: str, source_ns: int = 0) -> list[dict]:
        """One controller-state message (approach ... mating, end, idle)."""
        out = self._resume() if self.hold_until is not None else []  # live: in sync now
        return out + self._announce(source_ns, "state", name.strip().lower())

    def set_trial_name(self, name: str, source_ns: int = 0) -> list[dict]:
        """A new trial is announced (the player's ``rcbht/trial`` topic)."""
        out = self._resume() if self.hold_until is not None else []
        return out + self._announce(source_ns, "trial", name.strip())

    def history(self, kind: str, value: str) -> list[dict]:
        """A latched ``state`` or ``trial`` message published before this node started: the
        trial and state that run now. The samples held since the start belong to them (a
        fragment: flagged ``joined-mid-trial``); applied ``HISTORY_SETTLE`` s after the last
        of them once both are known (a latched topic replays several), at the first live
        message, or when the start-up hold runs out."""
        if kind == "state":
            self.hist_state = value.strip().lower()
        else:
            self.hist_name = value.strip() or None
        self.hist_wall = time.monotonic()  # several arrive in a burst: the last one counts
        if self.hold_until is None:
            return self._resume()
        return []

    def _resume(self) -> list[dict]:
        """End the start-up hold, applying the history (if any) before the held samples."""
        state, name = self.hist_state, self.hist_name
        self.hold_until = None
        self.hist_state = self.hist_name = None
        running = state is not None and state not in END_STATES
        tr = self.trial
        if tr is not None:  # started before the history came: a fragment unless live
            if (running or name) and not tr.stated and "joined-mid-trial" not in tr.flags:
                tr.flags.append("joined-mid-trial")
            return self._drain()
        if name and state not in END_STATES:  # after an end the name is the finished trial's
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
        return self.pending[0][3]

    def _holding(self) -> bool:
        return self.hold_until is not None and time.monotonic() < self.hold_until

    def tick(self, timeout: float) -> list[dict]:
        """Call periodically: applies held announcements, ends a trial after ``timeout`` s
        (wall) without a sample."""
        out: list[dict] = []
        now = time.monotonic()
        if self.pending and now - max(self.last_wall, self.pending[0][3]) > self.hold:
            out += self._drain(force=True)  # the stream went quiet: no later sample coming
        elif self.hold_until is not None and (not self._holding() or (
                self.hist_state and self.hist_name and now - self.hist_wall > HISTORY_SETTLE)):
            out += self._resume()  # the hold ran out, or the whole history has come
        if self.trial is not None and self.trial.encoder.n and now - self.last_wall > timeout:
            out += self.end("wrench timeout")
        return out

    def end(self, why: str, flush: bool = True, wall: float | None = None,
            sent: float | None = None) -> list[dict]:
        """End the trial: checkpoints of the running state and of the trial end."""
        out: list[dict] = []
        if flush:
            while self.queue:
                out += self._feed(*self.queue.popleft())
        tr = self.trial
        if tr is None:
            return out
        if tr.pending:
            tr.flags.append("states-without-samples:" + ",".join(tr.pending))
        tr.state_wall, tr.state_sent = wall or time.time(), sent
        if tr.stated and why not in (f"state {s}" for s in END_STATES):
            tr.flags.append(f"interrupted:{why}")  # no end message: the last state is cut
        if tr.encoder.n:
            tr.encoder.finished = True
            out += self._closed()
            if tr.current is not None:
                out.append(self._checkpoint(tr.current, final=True))
            out.append(self._checkpoint("end", final=True, why=why))
        self.trial = None
        return out

    # ---------------------------------------------------------------- ordering
    def _announce(self, source_ns: int, kind: str, value: str) -> list[dict]:
        item = (source_ns, kind, value, time.monotonic(), time.time())
        k = len(self.pending)
        while k and source_ns and self.pending[k - 1][0] > source_ns:
            k -= 1
        self.pending.insert(k, item)
        return self._drain()

    def _drain(self, force: bool = False) -> list[dict]:
        if self.hold_until is not None and not self._holding():
            return self._resume()  # the start-up hold ran out (with or without history)
        out: list[dict] = []
        while self.pending:
            src = self.pending[0][0]
            while self.queue and (not src or self.queue[0][0] <= src):
                out += self._feed(*self.queue.popleft())
            seen_later = bool(self.queue) or self.last_fed_source > src
            if not (src == 0 or seen_later or force):
                return out
            _, kind, value, _, wall = self.pending.pop(0)
            late = bool(src) and self.last_fed_source > src
            if kind == "state" and value in END_STATES:
                self.end_source = max(self.end_source, src)
            out += self._apply(kind, value, late, wall, sent_wall(src, wall))
        while len(self.queue) > self.reorder and not self._holding():
            out += self._feed(*self.queue.popleft())
        return out

    def _apply(self, kind: str, value: str, late: bool, wall: float,
               sent: float | None = None) -> list[dict]:
        """Apply an announcement; ``wall`` is when it arrived, ``sent`` when it was published
        (the latency reference, when known)."""
        if kind == "trial":
            return self._new_trial_name(value)
        if value in END_STATES:
            return self.end(f"state {value}", flush=False, wall=wall, sent=sent)
        tr = self.trial
        if value not in STATES:
            if tr:
                tr.flags.append(f"unknown-state:{value}")
            return []
        out: list[dict] = []
        if value == STATES[0] and tr is not None and STATES[0] in (tr.current, *tr.pending):
            tr.flags.append(f"repeated-state:{value}")  # a republished state, same trial
            return out
        if value == STATES[0] and tr is not None and tr.current is not None:
            if late:
                tr.flags.append("state-late:approach")  # the start of this very trial
                return out
            out += self.end("approach restarts", flush=False)
            tr = None
        if tr is None:
            out += self._start()
            tr = self.trial
        last = tr.pending[-1] if tr.pending else tr.current
        if value == last:
            tr.flags.append(f"repeated-state:{value}")
            return out
        if late:
            tr.flags.append(f"state-late:{value}")
        tr.stated = True
        tr.state_wall, tr.state_sent = wall, sent
        if tr.current is not None and not tr.pending:
            out.append(self._checkpoint(tr.current, final=False))
        tr.pending.append(value)
        return out

    def _new_trial_name(self, name: str) -> list[dict]:
        tr = self.trial
        out: list[dict] = []
        if tr is not None and tr.encoder.n == 0 and not tr.published:
            tr.trial = name or tr.trial  # nothing was sent under the old name
            return [self._start_msg()]
        if tr is not None:
            out += self.end("next trial announced", flush=False)
        self.trial_name = name or None
        return out

    # -------------------------------------------------------------------- internals
    def _start(self) -> list[dict]:
        joined, self.joined = self.joined, False
        self.count += 1
        name = self.trial_name or f"trial-{self.count}"
        self.trial_name = None
        self.trial = _Trial(name, Encoder(self.config), run=f"{self.instance}-{self.count}")
        if joined:  # the node came up while a trial ran (latched history seen)
            self.trial.flags.append("joined-mid-trial")
        return [self._start_msg()]

    def _start_msg(self) -> dict:
        return {"schema": PRIMITIVE_SCHEMA, "kind": "trial_start", "trial": self.trial.trial,
                "run": self.trial.run, "profile": self.config.profile.name}

    def _feed(self, source_ns: int, stamp_ns: int, values: list[float]) -> list[dict]:
        out: list[dict] = []
        if self.trial is None:
            out += self._start()
        tr = self.trial
        t0 = stamp_ns if tr.t0_ns is None else tr.t0_ns  # the first *accepted* sample is 0
        t = (stamp_ns - t0) / 1e9
        try:
            tr.encoder.validate(t, values)  # before any state is pinned to this sample
            tr.t0_ns = t0
            out += self._prefixes_due(stamp_ns - t0)
            if tr.pending:  # states that start with this sample
                for name in tr.pending[:-1]:
                    tr.encoder.push_state(name, t)
                    out.append(self._checkpoint(name, final=False))
                tr.encoder.push_state(tr.pending[-1], t)
                tr.current = tr.pending[-1]
                tr.pending = []
            elif tr.current is None:
                tr.encoder.push_state(STATES[0], t)
                tr.current = STATES[0]
            tr.encoder.push(t, values)
            if tr.current == STATES[0] and tr.app_n < APPROACH_BUFFER:
                tr.app_t[tr.app_n] = t
                tr.app_w[tr.app_n] = values
                tr.app_n += 1
        except EncoderInputError as exc:
            self.rejected += 1
            tr.rejected += 1
            if tr.rejected == 1:
                tr.first_rejection = str(exc)
            return out
        self.last_fed_source = max(self.last_fed_source, source_ns)
        out += self._closed()
        if stamp_ns - t0 == tr.next_eval_ns:  # a grid time on this very sample
            out.append(self._prefix())
        return out

    def _prefixes_due(self, t_ns: int) -> list[dict]:
        """Anytime evaluations whose grid time lies before this sample (the rule of
        :class:`~rcbht_monitor.anytime.AnytimeMonitor`: grid ``t0 + j * eval_period``)."""
        tr = self.trial
        if not self.eval_ns:
            return []
        if tr.next_eval_ns is None:
            tr.next_eval_ns = t_ns + self.eval_ns
        out = []
        while tr.next_eval_ns < t_ns and tr.encoder.n:
            out.append(self._prefix())
        return out

    def _prefix(self) -> dict:
        """A prefix message: the encoder's state for an anytime evaluation at the grid time."""
        tr = self.trial
        msg = {**self._payload(), "kind": "prefix", "t": tr.next_eval_ns / 1e9,
               "eval_period": self.eval_ns / 1e9, "wall": time.time()}
        tr.next_eval_ns += self.eval_ns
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
                            "axis": ax, "index": done + k, "label": p.label,
                            "state": tr.current, **_prim_dict(p)})
            tr.published[ax] = n
        return out

    def _payload(self) -> dict:
        """What the composer needs to rebuild every layer of the trial so far."""
        tr = self.trial
        if self.lost > self.lost_reported:
            tr.flags.append(f"samples-lost:{self.lost - self.lost_reported}")
            self.lost_reported = self.lost
        rejected = ([f"sample-rejected:{tr.rejected} (first: {tr.first_rejection})"]
                    if tr.rejected else [])
        if tr.encoder.n < 2:
            rejected.append(f"too-few-samples:{tr.encoder.n}")  # no line can be fitted
        enc = tr.encoder
        opened = enc.open_segments()
        return {"schema": PRIMITIVE_SCHEMA, "trial": tr.trial, "run": tr.run,
                "profile": self.config.profile.name,
                "states": [list(s) for s in enc.states], "n_samples": enc.n,
                "t_first": enc.t_first if enc.n else 0.0, "t_last": enc.t_last if enc.n else 0.0,
                "thresholds": {ax: list(v) for ax, v in enc.thresholds().items()},
                "n_closed": enc.closed_count(),
                "open": {ax: (_prim_dict(p) if p else None) for ax, p in opened.items()},
                "flags": list(tr.flags) + rejected, "final": enc.finished}

    def _checkpoint(self, name: str, final: bool, why: str = "") -> dict:
        tr = self.trial
        return {**self._payload(), "kind": "checkpoint", "checkpoint": name, "final": final,
                "why": why, "pattern": tr.new_pattern(), "state_wall": tr.state_wall,
                "state_sent": tr.state_sent,
                "rejected": self.rejected, "wall": time.time()}


class ComposerCore:
    """Collects the closed primitives of a trial; at each checkpoint rebuilds every layer
    exactly as the encoder's snapshot does and emits the state summary."""

    def __init__(self, config: TaxonomyConfig, settle: bool = True) -> None:
        self.config = config
        self.settles = settle  # False: rebuild everything at each checkpoint (benchmarks)
        self._last_key: str | None = None
        self._last_summary: dict[str, Any] = {}
        self.trial: str | None = None
        self._tol = float(config.prim["tie_tolerance"])
        self.last_prefix = None
        self._reset(None)

    def primitive(self, msg: dict[str, Any]) -> None:
        """A ``trial_start`` or ``primitive`` message (other kinds are ignored here)."""
        if msg.get("kind") == "trial_start":
            self._reset(msg["trial"])
            return
        if msg.get("kind") != "primitive":
            return
        if msg["trial"] != self.trial:
            self._reset(msg["trial"])
        p = _prim(msg)
        p.label = msg["label"]
        ax = msg["axis"]
        rows = self.closed.setdefault(ax, {})
        rows[int(msg["index"])] = p
        got = self._gapless.get(ax, 0)
        while got in rows:  # how many of the first rows are all there
            got += 1
        self._gapless[ax] = got
        if self.settles and len(rows) % SETTLE_EVERY == 0:
            self.settle(ax)

    def settle(self, ax: str) -> None:
        """Settle the cleaned primitives and MC pairs that the axis's closed primitives fix
        for good (labelled with the thresholds of the last checkpoint or prefix, else the
        profile's), so that the next checkpoint does not have to (see
        :mod:`~.taxonomy.settled`)."""
        n = len(self.closed.get(ax, {}))
        if self._gapless.get(ax, 0) < n:
            return  # some missing: rows would not be the closed segments in order
        thr = self._thresholds.get(ax) or tuple(self.config.profile.thresholds[ax])
        closed = self._labelled_closed(ax, n, thr)
        if len(closed) == n:
            cfg = self.config
            self._settled.setdefault(ax, SettledAxis()).advance(closed, n, thr, cfg.prim, cfg.mc)

    def axis_primitives(self, axis: str) -> list[Primitive]:
        """The closed primitives of an axis so far, in order (for the composites topics)."""
        rows = self.closed.get(axis, {})
        return [rows[k] for k in sorted(rows)]

    def checkpoint(self, msg: dict[str, Any], received: float | None = None) -> dict[str, Any]:
        """The state summary for a checkpoint message (``received``: the wall time it
        arrived, for the latency stages)."""
        received = received or time.time()
        flags, complete, key = self._check(msg)
        if key != self._last_key:  # the end checkpoint repeats the last state's inputs
            self._last_key = key
            self._last_summary = checkpoint_summary(self._encoding(msg), msg.get("pattern"))
        return {"schema": SUMMARY_SCHEMA, "trial": msg["trial"], "checkpoint": msg["checkpoint"],
                "complete": complete, "flags": flags, "profile": msg.get("profile"),
                "run": msg.get("run"), "state_wall": msg.get("state_wall"),
                "state_sent": msg.get("state_sent"), "summary": self._last_summary,
                "walls": _walls(msg.get("state_sent"), msg.get("state_wall"), msg.get("wall"),
                                received)}

    def prefix(self, msg: dict[str, Any], received: float | None = None) -> dict[str, Any]:
        """The anytime features of a prefix message (the trial so far at grid time ``t``);
        its encoding stays in ``last_prefix`` (the node publishes its layers from it)."""
        received = received or time.time()
        flags, complete, _ = self._check(msg)
        enc = self.last_prefix = self._encoding(msg)
        return {"schema": PREFIX_SCHEMA, "trial": msg["trial"], "run": msg.get("run"),
                "t": msg["t"], "state": current_state(enc)[0], "complete": complete,
                "flags": flags, "profile": msg.get("profile"), "wall": msg.get("wall"),
                "eval_period": msg.get("eval_period"), "features": prefix_features(enc).tolist(),
                "walls": _walls(None, msg.get("wall"), msg.get("wall"), received)}

    def _check(self, msg: dict[str, Any]) -> tuple[list[str], bool, str]:
        """Flags and completeness of a checkpoint/prefix message; its cache key."""
        flags = list(msg.get("flags", []))
        if msg["trial"] != self.trial:
            flags.append("primitives-missing: composer joined mid-trial")
            self._reset(msg["trial"])
        if msg.get("profile") != self.config.profile.name:
            flags.append(f"profile-mismatch: segmenter {msg.get('profile')} composer "
                         f"{self.config.profile.name}")
        have = all(self._gapless.get(ax, 0) >= n for ax, n in msg["n_closed"].items())
        if not have:
            flags.append("primitives-missing")
        key = json.dumps([msg["trial"], msg["n_samples"], msg["n_closed"], msg["states"],
                          msg["thresholds"], msg["open"], have, msg["final"]], sort_keys=True)
        complete = have and not any(f.startswith(INCOMPLETE) for f in flags)
        return flags, complete, key

    def _encoding(self, msg: dict[str, Any], settle: bool | None = None):
        """Every layer of the trial so far: the closed primitives received plus the open
        segments in the message (what the segmenter's ``snapshot()`` would give). With
        ``settle`` (default: the core's), the cleaned primitives and MC pairs that can no
        longer change are kept between calls (see :mod:`~.taxonomy.settled`)."""
        raw, final = self._raw(msg)
        settle = self.settles if settle is None else settle
        settled = {ax: self._settled.setdefault(ax, SettledAxis()) if settle and n else
                   SettledAxis() for ax, n in final.items()}
        states = [(s, float(t)) for s, t in msg["states"]]
        return build_encoding(raw, msg["thresholds"], states, msg["n_samples"], msg["t_first"],
                              msg["t_last"], self.config, msg["final"], settled, final)

    def _raw(self, msg: dict[str, Any]) -> tuple[dict[str, list[Primitive]], dict[str, int]]:
        """Per axis: the labelled rows (closed primitives received, then the open segment),
        and how many of them are closed segments (0 when some are missing: then row k is
        not closed segment k)."""
        raw: dict[str, list[Primitive]] = {}
        final: dict[str, int] = {}
        for ax, n in msg["n_closed"].items():
            thr = self._thresholds[ax] = tuple(msg["thresholds"][ax])
            opened = msg["open"].get(ax)
            tail = label_segments({ax: [_prim(opened)] if opened else []}, {ax: thr},
                                  self._tol)[ax]
            closed = self._labelled_closed(ax, n, thr)
            raw[ax] = closed + tail
            final[ax] = n if len(closed) == n else 0
        return raw, final

    def _labelled_closed(self, ax: str, n: int, thr: tuple) -> list[Primitive]:
        """The first ``n`` closed primitives of an axis (those received), labelled with
        ``thr``; the labelled copies are kept and extended while the thresholds stay the same
        (the layers above only read them), so a checkpoint labels only what is new."""
        rows = self.closed.get(ax, {})
        done_thr, done = self._labelled.get(ax, (None, []))
        if done_thr != thr or len(done) > n:
            done = []  # other thresholds (or a shorter prefix): label them all again
        if self._gapless.get(ax, 0) < n:  # some missing: no cache
            keys = [k for k in range(n) if k in rows]
            return label_segments({ax: [rows[k] for k in keys]}, {ax: thr}, self._tol)[ax]
        done = done + label_segments({ax: [rows[k] for k in range(len(done), n)]}, {ax: thr},
                                     self._tol)[ax]
        self._labelled[ax] = (thr, done)
        return done

    def _reset(self, trial: str | None) -> None:
        self.trial = trial
        self.closed: dict[str, dict[int, Primitive]] = {}
        self._labelled: dict[str, tuple[tuple | None, list[Primitive]]] = {}
        self._settled: dict[str, SettledAxis] = {}  # per axis: what no later row changes
        self._thresholds: dict[str, tuple] = {}  # per axis: those of the last message
        self._gapless: dict[str, int] = {}  # per axis: rows 0 .. this - 1 all received


@dataclass
class _Judged:
    """What the monitor remembers of one trial run."""

    done: set[str] = field(default_factory=set)
    pattern: list[float] | None = None  # the last pattern features a summary carried
    policy: AlarmState | None = None
    alarm_t: float | None = None
    last_t: float = -math.inf


class MonitorCore:
    """Turns state summaries into verdicts (one per trial and checkpoint) and prefix
    features into ``p_failure`` updates and at most one anytime alarm per trial; latches the
    failure alarm from the first failure verdict or anytime alarm of the current trial.

    Summaries and prefix features come from two composers, so a late message of the previous
    trial can follow the first of the next: each (trial, run) keeps its own state (the last
    few of them), and only a (trial, run) not seen before makes a new current trial."""

    KEEP = 4

    def __init__(self, bundle: ModelBundle) -> None:
        self.bundle = bundle
        self.key: tuple | None = None  # the current trial run
        self.trial: str | None = None
        self.alarm = False  # the current trial's latch
        self.runs: dict[tuple, _Judged] = {}

    def _enter(self, msg: dict[str, Any]) -> tuple[tuple, _Judged]:
        key = (msg["trial"], msg.get("run"))
        if key not in self.runs:
            model: PrefixScorer | None = self.bundle.anytime
            self.runs[key] = _Judged(policy=model.policy.start() if model else None)
            while len(self.runs) > self.KEEP:
                self.runs.pop(next(iter(self.runs)))
            self.key, self.trial, self.alarm = key, msg["trial"], False
        return key, self.runs[key]

    def _latch(self, key: tuple) -> None:
        if key == self.key:
            self.alarm = True

    def summary(self, msg: dict[str, Any], received: float | None = None
                ) -> dict[str, Any] | None:
        """The verdict of a state summary (``received``: its arrival, wall time), or None
        for a checkpoint already judged."""
        received = received or time.time()
        key, run = self._enter(msg)
        summary, flags = msg["summary"], list(msg.get("flags", []))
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
            verdict.update(verdict="unknown", p_failure=math.nan)
            theirs, ours = msg.get("profile"), self.bundle.profile
            flags.append(f"profile-mismatch: summaries use {theirs}, model {ours}")
        verdict["complete"] = bool(msg.get("complete", True))
        verdict["flags"] = flags
        verdict["decision_ms"] = round(1000 * (time.perf_counter() - t0), 3)
        _timed(verdict, msg.get("state_wall"), msg.get("walls"), received)
        if run.alarm_t is not None:
            verdict["alarm_t"] = run.alarm_t
        if verdict["verdict"] == "failure":
            self._latch(key)
        return verdict

    def prefix(self, msg: dict[str, Any], received: float | None = None
               ) -> tuple[dict | None, dict | None]:
        """``(p_failure update, alarm verdict or None)`` for a prefix-features message;
        ``(None, None)`` without an anytime model or for a repeated grid time."""
        received = received or time.time()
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
        elif msg.get("eval_period") != model.eval_period:
            p, fired, complete = math.nan, False, False  # the policy counts the model's grid
            flags.append(f"eval-period-mismatch: segmenter {msg.get('eval_period')} s, model "
                         f"{model.eval_period} s (set the segmenter's eval_period)")
        else:
            p = float(model.p_failure_rows(np.asarray(msg["features"], float))[0])
            fired = run.policy.step(p)
        update = {"schema": P_FAILURE_SCHEMA, "trial": msg["trial"], "run": msg.get("run"),
                  "t": msg["t"], "state": msg.get("state"), "p_failure": p, "alarm": fired,
                  "complete": complete, "flags": flags}
        if not fired:
            return update, None
        run.alarm_t = msg["t"]
        self._latch(key)
        alarm = {**alarm_record(msg["trial"], msg["t"], p), "state": msg.get("state"),
                 "complete": complete, "flags": flags,
                 "decision_ms": round(1000 * (time.perf_counter() - t0), 3)}
        _timed(alarm, msg.get("wall"), msg.get("walls"), received)
        return update, alarm


def verdict_record(v: dict[str, Any]) -> dict[str, Any]:
    """The ``rcbht predict`` schema of a verdict (plus latency when known)."""
    out = {k: v[k] for k in ("trial", "checkpoint", "verdict", "p_failure", "failure_class")}
    if v["checkpoint"] == "alarm":
        out["t"] = v["t"]
    for k in ("latency_ms", "stages_ms"):
        if k in v:
            out[k] = v[k]
    return out


