"""The ROS-free chain of the online cores (segmenter -> composer -> monitor, every message
through JSON as on the wire) and the event streams the fault tests feed it."""

from __future__ import annotations

import itertools
import json
import time
import types
from collections import defaultdict

import numpy as np

from rcbht_monitor.features.checkpoints import EncodedTrial
from rcbht_monitor.io.trials import Trial
from rcbht_monitor.nodes.paths import bindir
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.messages import INCOMPLETE
from rcbht_monitor.online.monitor import MonitorCore
from rcbht_monitor.online.segmenter import SegmenterCore
from rcbht_monitor.online.validation import Runs

SIM_S = "SIM_HIRO_ONE_SA_SUCCESS/20160911-2207-SideApproach-S"  # 10 s, all four states


SIM_F = "SIM_HIRO_ONE_SA_ERROR_CHARAC/XX+x0.0074"  # a failure


REAL_LONG = "REAL_HIRO_ONE_SA_SUCCESS/20121127-HIROSA-S-24"  # 73 s, idle after 11.7 s


KEYS = ("checkpoint", "verdict", "p_failure", "failure_class")


BIN = bindir()  # beside the interpreter (pip) or in a colcon install space


def _wire(msg: dict) -> dict:
    """What crosses a std_msgs/String topic (the nodes' to_json)."""
    return json.loads(json.dumps(msg, allow_nan=True))


def _known_bug(m: dict) -> str:
    """The checkpoints the composer cannot handle (each has its xfail test below)."""
    if m["n_samples"] < 2:
        return "tiny checkpoint"  # test_tiny_checkpoint_gives_no_confident_verdict
    if m["states"] and m["states"][0][1] > m["t_first"]:
        return "state at a rejected sample"  # test_state_recorded_at_a_rejected_sample
    return ""


class Chain:
    """The three cores wired as the nodes are (``skip_known``: checkpoints that hit a known
    bug are recorded in ``known`` instead of being routed, so a fuzz run checks the rest)."""

    def __init__(self, bundle, reorder: int = 20, seg_config=None, comp_config=None,
                 skip_known: bool = False, slim: bool = False) -> None:
        self.seg = SegmenterCore(seg_config or bundle.config, reorder)
        self.comp = ComposerCore(comp_config or bundle.config, runs=Runs())
        self.mon = MonitorCore(bundle, announced=Runs())  # as the nodes check provenance
        self.skip_known = skip_known
        self.slim = slim  # keep only what the soak test checks (its memory is measured)
        self.checkpoints: list[dict] = []
        self.known: list[dict] = []
        self.emitted: list[dict] = []  # every checkpoint, in order (also those not routed)
        self.verdicts: list[dict] = []
        self.alarms: list[dict] = []  # anytime alarms
        self.updates = 0  # p_failure updates
        self.starts: list[str] = []

    def route(self, msgs: list[dict]) -> list[dict]:
        out = [_wire(m) for m in msgs]
        for m in out:
            if m["kind"] == "checkpoint":
                self.emitted.append({k: m[k] for k in ("trial", "checkpoint", "n_samples")})
                if self.skip_known and _known_bug(m):
                    self.known.append(m)  # not routed: the composer would raise
                    continue
                v = self.mon.summary(_wire(self.comp.checkpoint(m)))
                if self.slim:
                    m = {k: m[k] for k in ("trial", "checkpoint", "n_samples")}
                    v = v and {k: v[k] for k in ("trial", *KEYS, "complete", "flags")}
                self.checkpoints.append(m)
                if v is not None:
                    self.verdicts.append(v)
            elif m["kind"] == "prefix":
                update, alarm = self.mon.prefix(_wire(self.comp.prefix(m)))
                self.updates += update is not None
                if alarm is not None:
                    self.alarms.append(alarm)
            else:
                if m["kind"] == "trial_start":  # also on rcbht/runs
                    self.starts.append(m["trial"])
                    self.comp.runs.announce(m)
                    self.mon.announce(m)
                self.comp.primitive(m)
        return out

    def wrench(self, stamp_ns: int, values, src: int = 0, seq: int | None = None):
        return self.route(self.seg.wrench(stamp_ns, list(values), src, seq))

    def state(self, name: str, src: int = 0):
        return self.route(self.seg.state(name, src))

    def trial(self, name: str, src: int = 0):
        return self.route(self.seg.set_trial_name(name, src))

    def tick(self, timeout: float = 1.0):
        return self.route(self.seg.tick(timeout))

    def end(self, why: str = "test"):
        return self.route(self.seg.end(why))

    def keys(self, trial: str | None = None) -> list[tuple]:
        return [tuple(v[k] for k in KEYS) for v in self.verdicts
                if trial is None or v["trial"] == trial]


def offline(bundle, trial) -> list[tuple]:
    """``rcbht predict`` verdicts of a trial (no anytime alarm: ``Chain.alarms`` has those),
    as (checkpoint, verdict, p_failure, failure_class)."""
    return [tuple(v[k] for k in KEYS) for v in bundle.predict_trial(trial, anytime=False)]


def with_states(trial: Trial, states: list[tuple[str, float]], cfg) -> EncodedTrial:
    """The offline encoding of ``trial`` with the given reached states (not expressible as a
    HIRO state file, e.g. a skipped state: the states are named, as a bag's)."""
    copy = Trial(trial.name, trial.dataset, trial.path, trial.t, trial.wrench,
                 [t for _, t in states], trial.outcome,
                 state_names=tuple(name for name, _ in states))
    return EncodedTrial.of(copy, cfg)


_SOURCE = itertools.count(1)  # DDS source timestamps: increase across every publication


def publish(trial, states=None, name=True, end=True, seq0=0, offset_ns=0) -> list[tuple]:
    """The wrench_player's publications in order: trial name, each state just before its first
    sample, the samples, "end". Events carry a source timestamp (publication order); the
    final "end" carries none, so it applies at once (as in test_online_core.replay)."""
    events: list[tuple] = []
    nxt = _SOURCE.__next__

    if name:
        events.append(("trial", trial.id if hasattr(trial, "id") else trial.trial_id, nxt()))
    at: dict[int, list[str]] = defaultdict(list)
    if isinstance(trial, Trial):
        for nm, t in (trial.reached_states() if states is None else states):
            at[int(np.searchsorted(trial.t, t, side="left"))].append(nm)
    else:  # a bags.Replay
        at.update(trial.state_at)
    for k, (t, row) in enumerate(zip(trial.t, trial.wrench)):
        for nm in at.get(k, ()):
            events.append(("state", nm, nxt()))
        events.append(("wrench", round(float(t) * 1e9) + offset_ns, row.tolist(), nxt(),
                       seq0 + k + 1))
    if end:
        events.append(("state", "end", 0))
    return events


def delay_states(events: list[tuple], late: int) -> list[tuple]:
    """Every state message arrives after the ``late`` samples published after it."""
    out: list[tuple] = []
    held: list[list] = []  # [samples still to pass, event]
    for ev in events:
        if ev[0] == "trial" or (ev[0] == "state" and not ev[2]):
            out.append(ev)
            continue
        if ev[0] != "wrench":
            if late == 0:
                out.append(ev)
            else:
                held.append([late, ev])
            continue
        out.append(ev)
        for h in held:
            h[0] -= 1
        out += [h[1] for h in held if h[0] == 0]
        held = [h for h in held if h[0] > 0]
    return out + [h[1] for h in held]


def in_bursts(events: list[tuple], size: int) -> list[tuple]:
    """Samples delivered ``size`` at a time, the announcements of a burst after it."""
    out: list[tuple] = []
    burst: list[tuple] = []
    notes: list[tuple] = []
    for ev in events:
        (burst if ev[0] == "wrench" else notes).append(ev)
        if len(burst) == size:
            out += burst + notes + [("burst",)]
            burst, notes = [], []
    return out + burst + notes


def deliver(chain: Chain, events: list[tuple], source: bool = True, clock=None,
            period: float = 0.0, burst_dt: float = 0.0) -> None:
    """Feed events to the chain (``period``: wall seconds per sample); ``("burst",)``
    advances the clock by ``burst_dt`` and ticks, as the node's timer does."""
    for ev in events:
        kind = ev[0]
        if kind == "wrench":
            if clock is not None and period:
                clock.advance(period)
            chain.wrench(ev[1], ev[2], ev[3] if source else 0, ev[4])
        elif kind == "state":
            chain.state(ev[1], ev[2] if source else 0)
        elif kind == "trial":
            chain.trial(ev[1], ev[2] if source else 0)
        elif kind == "burst" and clock is not None:
            clock.advance(burst_dt)
            chain.tick(1.0)


def incomplete(flags: list[str]) -> bool:
    return any(f.startswith(INCOMPLETE) for f in flags)


def time_module(monotonic) -> types.SimpleNamespace:
    """The ``time`` module with another ``monotonic``."""
    names = {k: getattr(time, k) for k in dir(time) if not k.startswith("_")}
    return types.SimpleNamespace(**{**names, "monotonic": monotonic})
