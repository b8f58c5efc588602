"""Bag faults: missing topics, wrong types, unreadable bags, no states, a dropped topic."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rcbht_monitor.io.bags import BagError
from rcbht_monitor.io.loading import convert, load_playback

from helpers.chain import SIM_S, Chain, deliver, publish

_W, _S = "geometry_msgs/msg/WrenchStamped", "std_msgs/msg/String"


def _write_bag(path: Path, topics: dict[str, str], n: int = 30, storage: str = "mcap",
               bad_sample: int | None = None) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    ty = store.types
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3

    def message(msgtype: str, k: int, topic: str):
        if msgtype == "geometry_msgs/msg/WrenchStamped":
            ns = 10**12 + k * 5_000_000
            v = math.nan if k == bad_sample else 1.0 + 0.1 * k
            vec = ty["geometry_msgs/msg/Vector3"]
            return ty[msgtype](
                header=ty["std_msgs/msg/Header"](stamp=ty["builtin_interfaces/msg/Time"](
                    sec=ns // 10**9, nanosec=ns % 10**9), frame_id="ft"),
                wrench=ty["geometry_msgs/msg/Wrench"](force=vec(x=v, y=0.0, z=0.0),
                                                      torque=vec(x=0.0, y=0.0, z=0.0)))
        if msgtype == "std_msgs/msg/String":
            text = "rotation" if topic.endswith("state") else "BAG/trial"
            return ty[msgtype](data="approach" if k == 0 and topic.endswith("state") else text)
        return ty[msgtype](data=k)  # std_msgs/msg/Int32

    with Writer(path, version=8, storage_plugin=plugin) as writer:
        conns = {t: writer.add_connection(t, m, typestore=store) for t, m in topics.items()}
        for k in range(n):
            for topic, msgtype in topics.items():
                if topic.endswith("state") and k not in (0, n // 2):
                    continue
                if topic == "/rcbht/trial" and k:
                    continue
                writer.write(conns[topic], 10**12 + k * 5_000_000,
                             store.serialize_cdr(message(msgtype, k, topic), msgtype))
    return path


@pytest.mark.parametrize("topics, n, storage, match", [
    ({"/controller_state": _S}, 30, "mcap", r"no /wrench topic \(topics: /controller_state"),
    ({"/controller_state": _S}, 30, "sqlite3", r"no /wrench topic"),
    ({"/wrench": _S, "/controller_state": _S}, 30, "mcap",
     r"/wrench has type std_msgs/msg/String, expected geometry_msgs/msg/WrenchStamped"),
    ({"/wrench": _W, "/controller_state": "std_msgs/msg/Int32"}, 30, "mcap",
     r"/controller_state has type std_msgs/msg/Int32, expected std_msgs/msg/String"),
    ({"/wrench": _W, "/controller_state": _S}, 0, "mcap", r"no messages on /wrench"),
])
def test_bad_bags_raise_bag_error_naming_the_topic(tmp_path, topics, n, storage, match):
    bag = _write_bag(tmp_path / "bag", topics, n, storage)
    with pytest.raises(BagError, match=match):
        load_playback(bag)


def test_unreadable_bag(tmp_path):
    folder = tmp_path / "junk"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: [")
    with pytest.raises(BagError, match="cannot open the bag"):
        load_playback(folder)
    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(32))
    with pytest.raises(BagError, match="cannot open the bag"):
        load_playback(tmp_path / "x.mcap")


def test_bag_without_states_and_with_a_nan_sample(tmp_path, bundle):
    """No /controller_state: a warning and one Approach; a NaN sample in the bag is replayed
    and rejected online, so the verdicts are incomplete."""
    bag = _write_bag(tmp_path / "bag", {"/wrench": _W, "/rcbht/trial": _S}, 200, bad_sample=50)
    rp = load_playback(bag)
    assert [w.code for w in rp.warnings] == ["bag-no-states"]
    assert rp.trial_id == "BAG/trial" and rp.state_at == {} and len(rp.t) == 200
    chain = Chain(bundle)
    deliver(chain, publish(rp))
    assert [v["checkpoint"] for v in chain.verdicts] == ["approach", "end"]
    assert all(not v["complete"] for v in chain.verdicts)


def test_converted_bag_with_a_dropped_topic(data_dir, tmp_path):
    """A real converted bag rewritten without /wrench: BagError names the topic."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    src = convert(data_dir / SIM_S, tmp_path / "full")
    store = get_typestore(Stores.ROS2_JAZZY)
    with AnyReader([src], default_typestore=store) as reader, \
            Writer(tmp_path / "cut", version=8) as writer:
        conns = {}
        for c in reader.connections:
            if c.topic != "/wrench":
                conns[c.id] = writer.add_connection(c.topic, c.msgtype, typestore=store)
        for c, ts, raw in reader.messages():
            if c.id in conns:
                writer.write(conns[c.id], ts, raw)
    with pytest.raises(BagError, match=r"no /wrench topic .*/controller_state"):
        load_playback(tmp_path / "cut")
