"""Trials from rosbag2 bags: the split of a multi-trial bag by the task's states (end states,
the first state again, the idle timeout), names, topics, errors; the writer checked by an
independent MCAP reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rcbht_monitor.io.bags import BagError, read_bag_trials, write_bag
from rcbht_monitor.io.loading import convert, load_playback
from rcbht_monitor.io.playback import Playback, playback_of
from rcbht_monitor.io.synthetic import synthetic_trial, write_trial
from rcbht_monitor.io.trials import load_trial

from helpers.bags import CELL_STATES, TOPICS, cell_bag, cell_task, renamed, synthetic_trials


def _same(got, want, names) -> None:
    """A trial read from a bag holds the samples and the reached states of the original."""
    assert np.array_equal(got.t, want.t - want.t[0]) and np.array_equal(got.wrench, want.wrench)
    reached = [(names[k], t) for k, (_, t) in enumerate(want.reached_states())]
    assert got.reached_states() == reached
    assert got.state_names == tuple(n for n, _ in reached)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_multi_trial_bag_splits_into_its_trials(tmp_path, storage):
    task = cell_task(tmp_path)
    trials = synthetic_trials()
    bag = cell_bag(tmp_path / "run1", trials, storage=storage)
    got, warns = read_bag_trials(bag, task)
    assert [g.name for g in got] == ["run1#1", "run1#2", "run1#3"]
    assert {g.dataset for g in got} == {tmp_path.name} and all(g.path == bag for g in got)
    assert all(g.outcome is None and not g.warnings for g in got) and warns == []
    for g, t in zip(got, trials):
        _same(g, t, CELL_STATES)
    assert got[1].state_names == ("Reach",)  # the failure never left its first state


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_without_end_states_the_idle_timeout_or_the_first_state_ends_a_trial(tmp_path, storage):
    task = cell_task(tmp_path)
    trials = synthetic_trials()
    idle = cell_bag(tmp_path / "idle", trials, storage=storage, end_state=None,
                    gap=task.idle_timeout + 0.5)
    got, _ = read_bag_trials(idle, task)
    assert len(got) == 3
    for g, t in zip(got, trials):
        _same(g, t, CELL_STATES)
    # back to back (gap below the timeout): the first state again starts the next trial;
    # the failure (Reach only) runs on into the next trial's Reach, a repeated state
    tight = cell_bag(tmp_path / "tight", trials, storage=storage, end_state=None, gap=0.005)
    got, _ = read_bag_trials(tight, task)
    assert [len(g.t) for g in got] == [len(trials[0].t), len(trials[1].t) + len(trials[2].t)]
    assert got[1].state_names == tuple(CELL_STATES)


def test_topics_from_options_with_or_without_slash_and_a_namespace(tmp_path):
    task = cell_task(tmp_path)
    bag = cell_bag(tmp_path / "ns", synthetic_trials()[:1], wrench_topic="/ur5/ft/wrench",
                   state_topic="/ur5/cell/state")
    with pytest.raises(BagError, match=r"no /ft/wrench topic \(topics: /ur5/ft/wrench "
                                       r"\(geometry_msgs/msg/WrenchStamped\), /ur5/cell/state"):
        read_bag_trials(bag, task)
    for wrench, state in (("/ur5/ft/wrench", "/ur5/cell/state"), ("ur5/ft/wrench", "cell/state")):
        got, _ = read_bag_trials(bag, task, wrench_topic=wrench, state_topic=state)
        assert len(got) == 1 and got[0].state_names == tuple(CELL_STATES)


def test_samples_outside_trials_and_unreached_states_are_reported(tmp_path):
    task = cell_task(tmp_path)
    trial = synthetic_trial("success", seed=1, duration=3.0)
    rp = playback_of(renamed(trial, CELL_STATES))
    late = Playback("x", rp.t, rp.wrench, {k + 200: v for k, v in rp.state_at.items()
                                           if k + 200 < len(rp.t)})
    got, warns = read_bag_trials(write_bag(tmp_path / "late", [late], **_cell_topics()), task)
    assert [w.code for w in warns] == ["bag-unassigned-samples"]
    assert warns[0].severity == "warning"
    assert f"200 of {len(rp.t)} wrench samples" in warns[0].message
    assert len(got[0].t) == len(rp.t) - 200 and got[0].t[0] == 0.0
    # a state announced together with the end: never reached; one sample after the end
    ends = Playback("y", rp.t, rp.wrench, {0: ["Reach"], len(rp.t) - 1: ["Turn", "done"]})
    got, warns = read_bag_trials(write_bag(tmp_path / "ends", [ends], **_cell_topics()), task)
    assert got[0].state_names == ("Reach",) and len(got[0].t) == len(rp.t) - 1
    assert [w.code for w in got[0].warnings] == ["state-without-samples"]
    assert "Turn announced after the last sample" in got[0].warnings[0].message
    assert [(w.code, w.severity) for w in warns] == [("bag-unassigned-samples", "info")]


def _cell_topics() -> dict:
    return {"wrench_topic": TOPICS["wrench"], "state_topic": TOPICS["state"],
            "end_state": "done"}


def test_a_state_outside_the_task_is_an_error_naming_bag_time_and_states(tmp_path):
    task = cell_task(tmp_path)
    trial = synthetic_trial("success", seed=1, duration=3.0)
    bag = cell_bag(tmp_path / "odd", [trial], names=("Reach", "Twist", "Push", "Seat"))
    t_twist = 1.7e9 + trial.reached_states()[1][1]
    with pytest.raises(BagError, match=rf"{bag}: state 'Twist' at t={t_twist:.3f} s .*on "
                       r"/cell/state is not a state of task 'hiro_snap' \(states: Reach, Turn, "
                       r"Push, Seat; end states: done, abort\)"):
        read_bag_trials(bag, task)


def test_a_trial_without_samples_and_a_bag_without_the_state_topic(tmp_path):
    task = cell_task(tmp_path)
    rp = playback_of(renamed(synthetic_trial("failure", seed=1, duration=1.0), CELL_STATES))
    rp.state_at = {0: ["Reach", "done"], 100: ["Reach"]}
    bag = write_bag(tmp_path / "empty", [rp], **_cell_topics())
    with pytest.raises(BagError, match=r"empty: trial #1 \(state 'Reach' at t=0\.000 s, "
                       r"record time\) has no wrench samples"):
        read_bag_trials(bag, task)
    with pytest.raises(BagError, match=r"no /cell/state topic \(topics: /ft/wrench "
                       r"\(geometry_msgs/msg/WrenchStamped\), /controller_state "
                       r"\(std_msgs/msg/String\)\)"):
        read_bag_trials(write_bag(tmp_path / "other", [rp], wrench_topic="/ft/wrench"), task)


def test_a_converted_bag_keeps_its_trial_name_and_outcome(tmp_path):
    trial = synthetic_trial("success", seed=4, duration=2.0)
    folder = write_trial(trial, tmp_path / "SYN_SUCCESS" / "T4")
    bag = convert(folder, tmp_path / "conv")
    (got,), warns = read_bag_trials(bag)
    assert (got.dataset, got.name, got.outcome) == ("SYN_SUCCESS", "T4", "success")
    assert load_playback(bag).trial_id == "SYN_SUCCESS/T4"  # rcbht replay reads it as before
    want = load_trial(folder)
    _same(got, want, [n for n, _ in want.reached_states()])


def test_the_writer_records_qos_and_an_independent_reader_agrees(tmp_path):
    """The MCAP bag read with mcap + mcap-ros2-support: topics, schemas, stamps, values;
    metadata.yaml holds each topic's offered QoS (state transient local, wrench volatile)."""
    pytest.importorskip("mcap_ros2.decoder", reason="mcap-ros2-support is not installed")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    trials = synthetic_trials()
    bag = cell_bag(tmp_path / "x", trials)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {t["topic_metadata"]["name"]: yaml.safe_load(t["topic_metadata"]["offered_qos_profiles"])
           for t in meta["topics_with_message_count"]}
    assert {k: q[0]["durability"] for k, q in qos.items()} == {"/ft/wrench": 2, "/cell/state": 1}
    stamps, rows, states = [], [], []
    with next(Path(bag).glob("*.mcap")).open("rb") as fh:
        for schema, channel, message, msg in make_reader(
                fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/ft/wrench":
                assert schema.name == "geometry_msgs/msg/WrenchStamped"
                stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                assert stamps[-1] == message.log_time
                f, m = msg.wrench.force, msg.wrench.torque
                rows.append([f.x, f.y, f.z, m.x, m.y, m.z])
            else:
                states.append(msg.data)
    assert len(rows) == sum(len(t.t) for t in trials)
    assert np.array_equal(np.array(rows), np.vstack([t.wrench for t in trials]))
    assert stamps[0] == 1_700_000_000 * 10**9 and np.all(np.diff(stamps) > 0)
    assert states == ["REACH", " turn ", "Push", "seat", "done", "REACH", "done",
                      "REACH", " turn ", "Push", "seat", "done"]


def test_the_player_plays_every_trial_of_a_folder_of_bags_and_trial_folders(tmp_path):
    from rcbht_monitor.io.loading import load_playbacks

    task = cell_task(tmp_path)
    trials = synthetic_trials()
    cell_bag(tmp_path / "inputs" / "bags" / "run1", trials, storage="mcap")
    for k, t in enumerate(trials[:2]):
        write_trial(t, tmp_path / "inputs" / "folders" / f"trial{k}")
    plays = load_playbacks(tmp_path / "inputs", task)
    assert [p.trial_id for p in plays] == ["bags/run1#1", "bags/run1#2", "bags/run1#3",
                                           "folders/trial0", "folders/trial1"]
    assert all(np.allclose(p.wrench, t.wrench, rtol=1e-7, atol=1e-9)  # folders: 9 digits
               for p, t in zip(plays, trials + trials[:2]))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no trials under .*empty \(holding nothing\): "
                       r"looked for trial folders with R_Torques.dat"):
        load_playbacks(tmp_path / "empty", task)


def test_bag_hash_n_selects_one_trial_everywhere_a_path_is_taken(tmp_path):
    from rcbht_monitor.io.loading import load_playbacks
    from rcbht_monitor.io.sources import find_inputs

    task = cell_task(tmp_path)
    bag = cell_bag(tmp_path / "run1", synthetic_trials(), storage="mcap")
    assert [p.trial_id for p in load_playbacks(f"{bag}#2", task)] == [f"{tmp_path.name}/run1#2"]
    assert [r.index for r in find_inputs([f"{bag}#3"], task)] == [3]
    with pytest.raises(FileNotFoundError, match="holds 3 trial"):
        load_playbacks(f"{bag}#4", task)
    with pytest.raises(FileNotFoundError, match="not found"):
        load_playbacks(tmp_path / "nothing#1", task)


def test_read_bag_and_load_playback_honour_the_task(tmp_path):
    """The task's topics and end states, not the defaults: a one-trial bag is its trial
    (as the player plays it), a bag of several names them, a bag without the task's state
    topic is one playback of its first state."""
    from rcbht_monitor.io.bags import read_bag

    task = cell_task(tmp_path)
    trials = synthetic_trials()
    one = cell_bag(tmp_path / "one", trials[:1])
    play = read_bag(one, task)
    assert play.trial_id == f"{tmp_path.name}/one#1"
    assert [s for names in play.state_at.values() for s in names] == CELL_STATES  # no 'done'
    assert load_playback(one, task).state_at == play.state_at
    default = read_bag(one)  # the default task's: 'wrench' matches /ft/wrench, no state topic
    assert default.state_at == {} and [w.code for w in default.warnings] == ["bag-no-states"]
    three = cell_bag(tmp_path / "three", trials)
    with pytest.raises(BagError, match=rf"holds 3 trials: give one as {three}#1 .. {three}#3"):
        load_playback(three, task)
    assert load_playback(f"{three}#2", task).trial_id == f"{tmp_path.name}/three#2"
    bare = write_bag(tmp_path / "bare", [playback_of(trials[0])], wrench_topic="/ft/wrench",
                     state_topic="/other")
    rp = load_playback(bare, task)
    assert rp.state_at == {} and len(rp.t) == len(trials[0].t)
    assert [str(w) for w in rp.warnings] == [
        "bare: no /cell/state topic: the whole bag is one Reach [bag-no-states]"]
