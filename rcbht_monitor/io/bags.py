"""rosbag2 I/O with rosbags (no ROS needed): the trials of a recorded bag, a bag of one trial
as a playback, and bags written as ``ros2 bag record`` lays them out. Reading any input
kind (folders, bags, ``<bag>#<n>``): :mod:`.loading`.

**Trials in a bag** (:func:`read_bag_trials`). A bag (MCAP or sqlite3) holds a wrench topic
(``geometry_msgs/msg/WrenchStamped``) and a state topic (``std_msgs/msg/String``), named by
the task (``topics``) or by the caller; a name matches with or without its leading ``/``, and a
relative name also matches one namespaced topic ending in it (``wrench`` -> ``/ur5/wrench``).
Messages are taken in the order they were recorded (record time); the samples' times are
their header stamps. One bag may hold many trials back to back:

- a trial starts with a state message of the task while no trial runs; the state starts at the
  first wrench sample recorded at or after its message, as does every later state (the rule of
  the online segmenter). Names match the task's case-insensitively, stripped of blanks; a
  repeated message of the running state is no transition; the task's first state while a
  later state runs ends the trial and starts the next one (the segmenter's "restarts");
- a trial ends at an end-state message (the task's ``end_states``), at the next trial's first
  state, at the end of the bag, or at its last sample before a gap of more than the task's
  ``idle_timeout`` seconds of record time without a sample (the samples after the gap
  belong to no trial until the next state message);
- samples before the first state message and between trials belong to no trial (an ``info``
  note, a warning when they are more than a tenth of the bag's samples);
- a state name outside the task's states and end states raises :class:`BagError` naming the
  bag, the message's time and the task's states (a wrong state list would make every verdict
  after it wrong, so no trial of such a bag is used);
- trials are named ``<bag>#<n>`` (n from 1; ``<bag>``: the bag folder's name, or the file's
  stem), unless the bag carries ``/rcbht/trial`` messages (as :func:`.loading.convert`
  writes): such a message names the trial that starts after it (``DATASET/NAME``; the outcome
  then comes from the dataset name, as for a HIRO folder).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rcbht_monitor.io.playback import Playback, playback_of
from rcbht_monitor.io.splitting import OpenTrial, TrialSplitter
from rcbht_monitor.io.trials import Trial, TrialWarning, outcome_from_name
from rcbht_monitor.taxonomy.task import Task, load_task

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
STATE_TYPE = "std_msgs/msg/String"
WRENCH_TOPIC = "/wrench"
STATE_TOPIC = "/controller_state"
TRIAL_TOPIC = "/rcbht/trial"
UNASSIGNED_WARN = 0.1  # share of a bag's samples outside every trial above which a warning


class BagError(ValueError):
    """A bag that cannot be used (missing topics, wrong types, unreadable, a state outside the
    task, a trial without samples); the message names the bag."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def is_bag(path: Path) -> bool:
    """A rosbag2 bag: a ``.mcap`` / ``.db3`` file or a folder holding ``metadata.yaml``."""
    return path.suffix in (".mcap", ".db3") or (path / "metadata.yaml").is_file()


def bag_name(path: Path) -> str:
    """The name a bag's trials are named after: the folder's name (also for a storage file
    inside a bag folder, e.g. ``<bag>/<bag>_0.mcap``), or a lone file's stem."""
    if path.suffix not in (".mcap", ".db3"):
        return path.name
    return path.parent.name if (path.parent / "metadata.yaml").is_file() else path.stem


# --------------------------------------------------------------------------- reading

@dataclass
class BagMessages:
    """The wrench samples and announcements of a bag, in record order: header stamps
    ``stamp`` and record times ``log`` (ns) of each sample, ``(record time, text)`` of each
    state and trial-name message."""

    path: Path
    wrench_topic: str
    state_topic: str | None
    stamp: np.ndarray
    log: np.ndarray
    wrench: np.ndarray
    states: list[tuple[int, str]] = field(default_factory=list)
    names: list[tuple[int, str]] = field(default_factory=list)


def read_messages(path: Path, wrench_topic: str = WRENCH_TOPIC,
                  state_topic: str | None = STATE_TOPIC, need_state: bool = False
                  ) -> BagMessages:
    """Read the wrench, state and ``/rcbht/trial`` messages of a bag.

    Args:
        path: a bag folder or its storage file.
        wrench_topic: the wrench topic (``geometry_msgs/msg/WrenchStamped``).
        state_topic: the controller-state topic (``std_msgs/msg/String``; None: none read).
        need_state: the state topic must be in the bag.

    Raises:
        BagError: the bag cannot be opened; it has no wrench topic (or no state topic, with
            ``need_state``; the message lists the topics it has), a topic of another type, or
            no wrench message.
    """
    from rosbags.highlevel import AnyReader

    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types
        raise BagError(f"{path}: cannot open the bag ({type(exc).__name__}: {exc})") from None
    try:
        conns = {c.topic: c for c in reader.connections}
        w = _find(conns, wrench_topic, WRENCH_TYPE, path)
        s = _find(conns, state_topic, STATE_TYPE, path, need_state) if state_topic else None
        tr = conns.get(TRIAL_TOPIC)
        tr = tr if tr is not None and tr.msgtype == STATE_TYPE else None
        out = BagMessages(path, w.topic, s.topic if s else None, np.empty(0), np.empty(0),
                          np.empty((0, 6)))
        stamp, log, rows = [], [], []
        for conn, ts, raw in reader.messages(connections=[c for c in (w, s, tr) if c]):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn is w:
                st = msg.header.stamp
                stamp.append(st.sec * 10**9 + st.nanosec)
                log.append(ts)
                f, m = msg.wrench.force, msg.wrench.torque
                rows.append([f.x, f.y, f.z, m.x, m.y, m.z])
            else:
                (out.names if conn is tr else out.states).append((ts, msg.data))
    finally:
        reader.close()
    if not stamp:
        raise BagError(f"{path}: no messages on {w.topic}")
    out.stamp, out.log = np.asarray(stamp, np.int64), np.asarray(log, np.int64)
    out.wrench = np.asarray(rows, float)
    return out


def _find(conns: dict, topic: str, msgtype: str, path: Path, required: bool = True):
    """The connection of ``topic`` (with or without its leading '/'; a relative name also
    matches the one topic ending in ``/topic``), or None when absent and not ``required``."""
    bare = topic.lstrip("/")
    c = conns.get("/" + bare) or conns.get(bare)
    if c is None and not topic.startswith("/"):
        ends = [v for k, v in conns.items() if k.endswith("/" + bare)]
        c = ends[0] if len(ends) == 1 else None
    if c is None:
        if not required:
            return None
        have = ", ".join(f"{k} ({v.msgtype})" for k, v in conns.items()) or "none"
        raise BagError(f"{path}: no {'/' + bare} topic (topics: {have})")
    if c.msgtype != msgtype:
        raise BagError(f"{path}: {c.topic} has type {c.msgtype}, expected {msgtype}")
    return c


def read_bag(path: str | Path, task: Task | str | Path | None = None,
             wrench_topic: str | None = None, state_topic: str | None = None) -> Playback:
    """A bag of one trial as a playback, by the task's states and end states
    (:func:`read_bag_trials`); a bag without the state topic as one playback of every
    sample, no state announced (the segmenter takes it as the task's first state; a
    ``bag-no-states`` warning).

    Args:
        path: a bag folder or its storage file.
        task: the task (None: the default task).
        wrench_topic, state_topic: topic names instead of the task's.

    Raises:
        BagError: as :func:`read_messages`; a bag holding no trial or several (the message
            names them as ``<bag>#<n>``), or as :func:`read_bag_trials`.
    """
    path, task = Path(path), load_task(task)
    state_topic = state_topic or task.topics["state"]
    m = read_messages(path, wrench_topic or task.topics["wrench"], state_topic)
    if m.state_topic is None:
        name = m.names[0][1] if m.names else bag_name(path)
        warn = TrialWarning(path.name, "bag-no-states", f"no {'/' + state_topic.lstrip('/')} "
                            f"topic: the whole bag is one {task.states[0]}")
        return Playback(name, (m.stamp - m.stamp[0]) / 1e9, m.wrench, {}, [warn])
    trials, warns = split_trials(m, task)
    if len(trials) != 1:
        several = f"{len(trials)} trials: give one as {path}#1 .. {path}#{len(trials)}"
        raise BagError(f"{path}: the bag holds " + (several if trials else
                       f"no trial (no state message of task {task.name!r} on "
                       f"{m.state_topic})"))
    play = playback_of(trials[0])
    play.warnings.extend(warns)
    return play


def read_bag_trials(path: str | Path, task: Task | str | Path | None = None,
                    wrench_topic: str | None = None, state_topic: str | None = None
                    ) -> tuple[list[Trial], list[TrialWarning]]:
    """Split a bag into its trials (the rules: this module's docstring).

    Args:
        path: a bag folder (``metadata.yaml``) or a ``.mcap`` / ``.db3`` file.
        task: the task (default: the default task) giving the states, end states, idle
            timeout and default topic names.
        wrench_topic, state_topic: topic names instead of the task's.

    Returns:
        The trials in record order (``t`` from the trial's first sample, state entries at
        their first samples, ``state_names`` the states announced), and the bag's warnings.

    Raises:
        BagError: as :func:`read_messages` (the state topic is required), a state name outside
            the task, or a trial without wrench samples.
    """
    path, task = Path(path), load_task(task)
    m = read_messages(path, wrench_topic or task.topics["wrench"],
                      state_topic or task.topics["state"], need_state=True)
    return split_trials(m, task)


def split_trials(m: BagMessages, task: Task) -> tuple[list[Trial], list[TrialWarning]]:
    """The trials of a bag's messages by ``task``'s rules (:func:`read_bag_trials`).

    Raises:
        BagError: a state name outside the task, or a trial without wrench samples.
    """
    path = m.path
    splitter = TrialSplitter(task)  # the rule the trial recorder applies too
    names = list(m.names)
    done: list[OpenTrial] = []
    unassigned = 0
    events = sorted([(ts, 0, k) for k, (ts, _) in enumerate(m.states)] +
                    [(ts, 1, i) for i, ts in enumerate(m.log)])  # a state before its sample
    for ts, kind, k in events:
        step = splitter.sample(ts, k) if kind else splitter.state(ts, m.states[k][1])
        if step.closed is not None:
            done.append(step.closed)
        if step.unknown is not None:
            raise BagError(f"{path}: state {step.unknown!r} at t={ts / 1e9:.3f} s (record "
                           f"time) on {m.state_topic} is not a state of task {task.name!r} "
                           f"(states: {', '.join(task.states)}; end states: "
                           f"{', '.join(task.end_states)}); fix the task file's states or "
                           "the recording")
        if step.started:
            while names and names[0][0] <= ts:  # the newest name announced before it
                step.trial.name = names.pop(0)[1]
        unassigned += kind == 1 and step.trial is None
    last = splitter.finish("bag-end")
    if last is not None:
        done.append(last)
    trials = [_trial(path, n, o, m, task) for n, o in enumerate(done, start=1)]
    warns = []
    if unassigned:
        share = unassigned / len(m.log)
        warns.append(TrialWarning(
            str(path), "bag-unassigned-samples",
            f"{unassigned} of {len(m.log)} wrench samples lie before the first state message "
            f"or between trials: they belong to no trial",
            "warning" if share > UNASSIGNED_WARN else "info"))
    if not trials:
        warns.append(TrialWarning(str(path), "bag-no-trials",
                                  f"no state message of task {task.name!r} on {m.state_topic}: "
                                  "no trial"))
    return trials, warns


def _trial(path: Path, n: int, o: OpenTrial, m: BagMessages, task: Task) -> Trial:
    """The :class:`Trial` of a split-off trial."""
    first = o.states[0][1] if o.states else (o.pending or ["?"])[0]
    if not o.samples:
        raise BagError(f"{path}: trial #{n} (state {first!r} at t={o.start_ns / 1e9:.3f} s, "
                       "record time) has no wrench samples before it ends")
    idx = np.asarray(o.samples)
    ns = m.stamp[idx]
    name = f"{bag_name(path)}#{n}"
    dataset, outcome = path.resolve().parent.name, None
    if o.name:  # announced on /rcbht/trial: DATASET/NAME
        dataset, _, name = o.name.rpartition("/")
        outcome = outcome_from_name(dataset)
    trial = Trial(name, dataset, path, (ns - ns[0]) / 1e9, m.wrench[idx],
                  [float((m.stamp[k] - ns[0]) / 1e9) for k, _ in o.states], outcome,
                  state_names=tuple(s for _, s in o.states))
    bad = ~np.isfinite(trial.wrench).all(axis=1)
    bad[1:] |= np.diff(ns) <= 0
    if bad.any():
        trial.warnings.append(TrialWarning(
            trial.id, "bag-bad-samples", f"{int(bad.sum())} samples with a non-finite value or "
            "a header stamp not after the previous one (the online segmenter rejects them)"))
    if first != task.states[0]:
        trial.warnings.append(TrialWarning(trial.id, "bag-first-state",
                                           f"starts with {first!r}, not {task.states[0]!r}"))
    if o.pending:
        trial.warnings.append(TrialWarning(trial.id, "state-without-samples",
                                           f"{', '.join(o.pending)} announced after the last "
                                           "sample: never reached"))
    return trial


# --------------------------------------------------------------------------- writing

class _Ros2Layout:
    """rosbags' bag writer with ``ros2 bag record``'s file names: ``<bag>/<bag>_0.mcap`` (or
    ``_0.db3``) beside ``metadata.yaml``, which names that file (rosbags alone writes
    ``<bag>/<bag>.mcap``). Made by :func:`open_bag`."""

    @staticmethod
    def make(out: Path, storage: str):
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise ValueError(f"storage must be one of {sorted(plugins)}, got {storage!r}")

        class Ros2Writer(Writer):
            def open(self) -> None:
                super().open()
                own = self.storage.path  # <bag>.<ext>, just created
                self.numbered = own.with_name(f"{self.path.name}_0{own.suffix}")
                if storage == "mcap":  # the open file moves with its name
                    own.rename(self.numbered)
                    self.storage.path = self.numbered

            def close(self) -> None:
                own, self.storage.path = self.storage.path, self.numbered
                super().close()  # metadata.yaml names the numbered file
                if own != self.numbered:
                    own.rename(self.numbered)

        return Ros2Writer(out, version=8, storage_plugin=plugins[storage])


def open_bag(out: str | Path, storage: str = "mcap"):
    """A new rosbag2 bag as ``ros2 bag record`` lays it out (rosbags ``Writer``, opened:
    ``add_connection``, ``write``, ``close``).

    Raises:
        FileExistsError: ``out`` exists.
        ValueError: an unknown ``storage``.
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new bag folder")
    writer = _Ros2Layout.make(out, storage)
    writer.open()
    return writer


def offered_qos(latched: bool) -> list:
    """The QoS a bag records as a topic's publisher's (reliable, keep last 1000; transient
    local when ``latched``, else volatile), as ``ros2 bag record`` writes it."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    never = QosTime(2147483647, 4294967295)
    durability = QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE
    return [Qos(QosHistory.KEEP_LAST, 1000, QosReliability.RELIABLE, durability, never, never,
                QosLiveliness.AUTOMATIC, never, False)]


def add_topics(writer, wrench_topic: str, state_topic: str, latched_state: bool = True):
    """The wrench and state connections of a new bag: ``(wrench, state)``."""
    store = _typestore()
    return (writer.add_connection(wrench_topic, WRENCH_TYPE, typestore=store,
                                  offered_qos_profiles=offered_qos(False)),
            writer.add_connection(state_topic, STATE_TYPE, typestore=store,
                                  offered_qos_profiles=offered_qos(latched_state)))


def write_bag(out: str | Path, playbacks: Sequence[Playback], storage: str = "mcap",
              wrench_topic: str = WRENCH_TOPIC, state_topic: str = STATE_TOPIC,
              trial_topic: str | None = None, end_state: str | None = "end",
              gap: float = 0.5, start: float = 0.0, latched_state: bool = True) -> Path:
    """Write trials back to back as one rosbag2 bag, as ``ros2 bag record`` of the wrench and
    state topics lays it out (``<out>/<name>_0.mcap`` or ``.db3``, ``metadata.yaml``; the
    publishers' QoS recorded: wrench volatile, the state topic transient local with
    ``latched_state``, else volatile).

    Trial k's samples are stamped ``start`` + its offset + their ``t`` from the trial's first
    sample (header stamp = record time); each state is recorded at its first sample, before
    it; ``end_state`` (None: none) 1 ns after the trial's last sample; the next trial starts
    ``gap`` s later. With ``trial_topic``, each trial's ``trial_id`` is recorded there at its
    first sample.

    Args:
        out: the bag folder to create (must not exist).
        playbacks: the trials, each as a :class:`Playback`.
        storage: ``"mcap"`` or ``"sqlite3"``.

    Raises:
        FileExistsError: ``out`` exists.
        ValueError: an unknown ``storage``.
    """
    out = Path(out)
    if storage not in ("mcap", "sqlite3"):
        raise ValueError(f"storage must be one of ['mcap', 'sqlite3'], got {storage!r}")
    store = _typestore()
    ty = store.types
    W, S, vec = ty[WRENCH_TYPE], ty[STATE_TYPE], ty["geometry_msgs/msg/Vector3"]

    def text(value: str) -> bytes:
        return store.serialize_cdr(S(data=value), STATE_TYPE)

    writer = open_bag(out, storage)
    try:
        cw, cs = add_topics(writer, wrench_topic, state_topic, latched_state)
        ct = None if trial_topic is None else writer.add_connection(
            trial_topic, STATE_TYPE, typestore=store, offered_qos_profiles=offered_qos(True))
        base = round(start * 1e9)
        for rp in playbacks:
            rel = np.round((rp.t - rp.t[0]) * 1e9).astype(np.int64) + base
            if ct is not None:
                writer.write(ct, int(rel[0]), text(rp.trial_id))
            for k, ns in enumerate(rel.tolist()):
                for name in rp.state_at.get(k, ()):
                    writer.write(cs, ns, text(name))
                sec, nsec = divmod(ns, 1_000_000_000)
                f = rp.wrench[k]
                msg = W(header=ty["std_msgs/msg/Header"](
                            stamp=ty["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                            frame_id="ft_sensor"),
                        wrench=ty["geometry_msgs/msg/Wrench"](
                            force=vec(x=f[0], y=f[1], z=f[2]), torque=vec(x=f[3], y=f[4], z=f[5])))
                writer.write(cw, ns, store.serialize_cdr(msg, WRENCH_TYPE))
            if end_state is not None:
                writer.write(cs, int(rel[-1]) + 1, text(end_state))
            base = int(rel[-1]) + round(gap * 1e9)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return out
