"""The composer core: closed primitives in; at each checkpoint every layer of the trial so far,
rebuilt exactly as the encoder's snapshot does, and its state summary out; at each prefix
message the anytime features."""

from __future__ import annotations

import json
import time
from typing import Any

from rcbht_monitor.features.checkpoints import checkpoint_summary
from rcbht_monitor.features.prefix import current_state, prefix_features
from rcbht_monitor.online.messages import (
    INCOMPLETE,
    PREFIX_SCHEMA,
    SUMMARY_SCHEMA,
    primitive_of,
    stage_walls,
)
from rcbht_monitor.online.validation import InvalidMessageError, Runs
from rcbht_monitor.taxonomy.behaviors import Behavior, behaviors
from rcbht_monitor.taxonomy.composites import MotionComposite, compose
from rcbht_monitor.taxonomy.config import TaxonomyConfig
from rcbht_monitor.taxonomy.encoder import (
    build_encoding,
    label_segments,
)
from rcbht_monitor.taxonomy.primitives import Primitive, clean_primitives
from rcbht_monitor.taxonomy.settled import SettledAxis

SETTLE_EVERY = 8  # closed primitives of an axis between two settle() calls


class ComposerCore:
    """Collects the closed primitives of a trial; at each checkpoint rebuilds every layer
    exactly as the encoder's snapshot does and emits the state summary.

    With ``runs`` (the node's: the runs the segmenter announced on ``rcbht/runs``), a
    message of another run than the last ``trial_start``'s is taken only for an announced
    run (a composer restarted mid-trial), else refused (:class:`InvalidMessageError`).

    Args:
        config: the task and threshold profile (the segmenter's).
        settle: keep the settled rows between checkpoints (False: rebuild everything at
            each one).
        runs: the announced runs (None: runs are not checked).
    """

    def __init__(self, config: TaxonomyConfig, settle: bool = True, runs: Runs | None = None
                 ) -> None:
        self.config = config
        self.settles = settle  # False: rebuild everything at each checkpoint (benchmarks)
        self.runs = runs
        self.run: str | None = None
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
            self.run = msg.get("run")
            return
        if msg.get("kind") != "primitive":
            return
        if self._other_run(msg) or msg["trial"] != self.trial:
            self._reset(msg["trial"])
        p = primitive_of(msg)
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

    def axis_layers(self, axis: str) -> tuple[list[MotionComposite], list[Behavior]]:
        """The motion composites and low-level behaviours of an axis's closed primitives so
        far (the layers topics; a checkpoint's layers also cover the open segment)."""
        cfg = self.config
        cleaned = clean_primitives([p.copy() for p in self.axis_primitives(axis)],
                                   cfg.prim["merge_amp_ratio"], cfg.prim["merge_dur_ratio"])
        mcs = compose(cleaned, None, cfg.mc)
        return mcs, behaviors(mcs, cfg.llb)

    def checkpoint(self, msg: dict[str, Any], received: float | None = None) -> dict[str, Any]:
        """The state summary for a checkpoint message.

        Args:
            msg: the checkpoint message.
            received: the wall time it arrived, for the latency stages (None: now).

        Returns:
            The ``rcbht/state_summary`` message.

        Raises:
            InvalidMessageError: a message of a run never announced.
        """
        received = received or time.time()
        flags, complete, key = self._check(msg)
        if key != self._last_key:  # the end checkpoint repeats the last state's inputs
            self._last_key = key
            self._last_summary = checkpoint_summary(self._encoding(msg), msg.get("pattern"))
        return {"schema": SUMMARY_SCHEMA, "trial": msg["trial"], "checkpoint": msg["checkpoint"],
                "complete": complete, "flags": flags, "profile": msg.get("profile"),
                "task": msg.get("task"), "run": msg.get("run"), "state_wall": msg.get("state_wall"),
                "state_sent": msg.get("state_sent"), "summary": self._last_summary,
                "walls": stage_walls(msg.get("state_sent"), msg.get("state_wall"), msg.get("wall"),
                                received)}

    def prefix(self, msg: dict[str, Any], received: float | None = None) -> dict[str, Any]:
        """The ``rcbht/prefix`` message (anytime features) of a prefix message, the trial
        so far at grid time ``t`` (arguments and errors as :meth:`checkpoint`); its
        encoding stays in ``last_prefix`` (the node publishes its layers from it)."""
        received = received or time.time()
        flags, complete, _ = self._check(msg)
        enc = self.last_prefix = self._encoding(msg)
        return {"schema": PREFIX_SCHEMA, "trial": msg["trial"], "run": msg.get("run"),
                "t": msg["t"], "t_first": msg["t_first"], "contact": msg["contact"],
                "state": current_state(enc)[0],
                "complete": complete,
                "flags": flags, "profile": msg.get("profile"), "task": msg.get("task"),
                "wall": msg.get("wall"), "eval_period": msg.get("eval_period"),
                "features": prefix_features(enc).tolist(),
                "walls": stage_walls(None, msg.get("wall"), msg.get("wall"), received)}

    def _check(self, msg: dict[str, Any]) -> tuple[list[str], bool, str]:
        """Flags and completeness of a checkpoint/prefix message; its cache key."""
        flags = list(msg.get("flags", []))
        if self._other_run(msg) or msg["trial"] != self.trial:
            flags.append("primitives-missing: composer joined mid-trial")
            self._reset(msg["trial"])
        if msg.get("profile") != self.config.profile.name:
            flags.append(f"profile-mismatch: segmenter {msg.get('profile')} composer "
                         f"{self.config.profile.name}")
        if msg.get("task") != self.config.task.tag:
            flags.append(f"task-mismatch: segmenter {msg.get('task')} composer "
                         f"{self.config.task.tag}")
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
            tail = label_segments({ax: [primitive_of(opened)] if opened else []}, {ax: thr},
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

    def _other_run(self, msg: dict[str, Any]) -> bool:
        """The message is of an announced run other than the current one (it becomes the
        current run).

        Raises:
            InvalidMessageError: a run never announced (``unannounced-run``).
        """
        if self.runs is None or msg.get("run") == self.run:
            return False
        if not self.runs.known(msg):
            raise InvalidMessageError("unannounced-run", str(msg.get("run"))[:64])
        self.run = msg.get("run")
        return True

    def _reset(self, trial: str | None) -> None:
        self.trial = trial
        self.closed: dict[str, dict[int, Primitive]] = {}
        self._labelled: dict[str, tuple[tuple | None, list[Primitive]]] = {}
        self._settled: dict[str, SettledAxis] = {}  # per axis: what no later row changes
        self._thresholds: dict[str, tuple] = {}  # per axis: those of the last message
        self._gapless: dict[str, int] = {}  # per axis: rows 0 .. this - 1 all received
