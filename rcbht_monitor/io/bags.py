"""rosbag2 I/O with rosbags (no ROS needed): convert a trial to a bag, read a bag back as a
playback (wrench samples + controller-state transitions)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rcbht_monitor.io.playback import Playback, announce_at, load_playback
from rcbht_monitor.io.trials import TrialWarning

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
STATE_TYPE = "std_msgs/msg/String"
WRENCH_TOPIC = "/wrench"
STATE_TOPIC = "/controller_state"
TRIAL_TOPIC = "/rcbht/trial"


class BagError(ValueError):
    """A bag that cannot be replayed (missing topics, wrong types, unreadable)."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def convert(trial_path: str | Path, out: str | Path) -> Path:
    """Write a trial as a rosbag2 MCAP bag (``/wrench`` and ``/controller_state``) that
    ``ros2 bag play`` accepts; stamps are the recorded times."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )
    from rosbags.rosbag2 import StoragePlugin, Writer

    rp = load_playback(trial_path)
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new bag folder")
    store = _typestore()
    W = store.types["geometry_msgs/msg/WrenchStamped"]
    S = store.types["std_msgs/msg/String"]
    hdr = store.types["std_msgs/msg/Header"]
    stamp_t = store.types["builtin_interfaces/msg/Time"]
    vec = store.types["geometry_msgs/msg/Vector3"]
    wr = store.types["geometry_msgs/msg/Wrench"]
    never = QosTime(2147483647, 4294967295)

    def qos(durability):
        return [Qos(QosHistory.KEEP_LAST, 1000, QosReliability.RELIABLE, durability,
                    never, never, QosLiveliness.AUTOMATIC, never, False)]

    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        cw = writer.add_connection(WRENCH_TOPIC, WRENCH_TYPE, typestore=store,
                                   offered_qos_profiles=qos(QosDurability.VOLATILE))
        cs = writer.add_connection(STATE_TOPIC, STATE_TYPE, typestore=store,
                                   offered_qos_profiles=qos(QosDurability.TRANSIENT_LOCAL))
        ct = writer.add_connection(TRIAL_TOPIC, STATE_TYPE, typestore=store,
                                   offered_qos_profiles=qos(QosDurability.TRANSIENT_LOCAL))
        writer.write(ct, round(float(rp.t[0]) * 1e9), store.serialize_cdr(S(data=rp.trial_id),
                                                                          STATE_TYPE))
        for k in range(len(rp.t)):
            ns = round(float(rp.t[k]) * 1e9)
            for name in rp.state_at.get(k, ()):
                writer.write(cs, ns, store.serialize_cdr(S(data=name), STATE_TYPE))
            sec, nsec = divmod(ns, 1_000_000_000)
            f = rp.wrench[k]
            msg = W(header=hdr(stamp=stamp_t(sec=sec, nanosec=nsec), frame_id="ft_sensor"),
                    wrench=wr(force=vec(x=f[0], y=f[1], z=f[2]),
                              torque=vec(x=f[3], y=f[4], z=f[5])))
            writer.write(cw, ns, store.serialize_cdr(msg, WRENCH_TYPE))
        writer.write(cs, round(float(rp.t[-1]) * 1e9) + 1,
                     store.serialize_cdr(S(data="end"), STATE_TYPE))
    return out


def read_bag(path: Path) -> Playback:
    """A rosbag2 bag (MCAP or sqlite3) with the wrench and state topics as a playback."""
    from rosbags.highlevel import AnyReader

    store = _typestore()
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several types
        raise BagError(f"{path}: cannot open the bag ({type(exc).__name__}: {exc})") from None
    try:
        conns = {c.topic: c for c in reader.connections}
        w = _find(conns, WRENCH_TOPIC, WRENCH_TYPE, path)
        s = conns.get(STATE_TOPIC) or conns.get(STATE_TOPIC.lstrip("/"))
        if s is not None and s.msgtype != STATE_TYPE:
            raise BagError(f"{path}: {s.topic} has type {s.msgtype}, expected {STATE_TYPE}")
        tr = conns.get(TRIAL_TOPIC)
        tr = tr if tr is not None and tr.msgtype == STATE_TYPE else None
        t, rows, states, name = [], [], [], path.stem if path.suffix else path.name
        for conn, ts, raw in reader.messages(connections=[c for c in (w, s, tr) if c]):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn is tr:
                name = msg.data
            elif conn is w:
                st = msg.header.stamp
                t.append(st.sec * 10**9 + st.nanosec)
                f, m = msg.wrench.force, msg.wrench.torque
                rows.append([f.x, f.y, f.z, m.x, m.y, m.z])
            else:
                states.append((ts, msg.data))
    finally:
        reader.close()
    if not t:
        raise BagError(f"{path}: no messages on {w.topic}")
    ns = np.asarray(t, dtype=np.int64)
    warns = []
    if s is None:
        warns.append(TrialWarning(path.name, "bag-no-states",
                                  f"no {STATE_TOPIC} topic: the whole bag is one Approach"))
    state_at = announce_at(ns, [(s, ts) for ts, s in states if s not in ("end", "idle")])
    t_rel = (ns - ns[0]) / 1e9
    return Playback(name, t_rel, np.asarray(rows, float), dict(state_at), warns)


def _find(conns: dict, topic: str, msgtype: str, path: Path):
    c = conns.get(topic) or conns.get(topic.lstrip("/"))
    if c is None:
        have = ", ".join(f"{k} ({v.msgtype})" for k, v in conns.items()) or "none"
        raise BagError(f"{path}: no {topic} topic (topics: {have})")
    if c.msgtype != msgtype:
        raise BagError(f"{path}: {c.topic} has type {c.msgtype}, expected {msgtype}")
    return c
