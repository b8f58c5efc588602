"""Every input a command or node reads a trial from, by one rule: a HIRO trial folder, a
dataset or folder of datasets, a rosbag2 bag (a folder holding ``metadata.yaml``, or its
``.mcap`` / ``.db3`` file), ``<bag>#<n>`` (the bag's n-th trial), or a folder of bags, read
by the task's states, end states and topics (or the topics given).

:func:`load_trial_input` gives one trial (``rcbht plot``, ``encode``, ``convert``);
:func:`load_playbacks` every trial under a path as the player publishes it (``rcbht
replay``, the wrench player); both find the trials as every other command does
(:func:`~.sources.find_inputs`).
"""

from __future__ import annotations

from pathlib import Path

from rcbht_monitor.io.bags import TRIAL_TOPIC, is_bag, read_bag, write_bag
from rcbht_monitor.io.labels import Labels, split_index
from rcbht_monitor.io.playback import Playback, playback_of
from rcbht_monitor.io.sources import TrialRef, find_inputs, nothing_found
from rcbht_monitor.io.trials import Trial, TrialWarning
from rcbht_monitor.taxonomy.task import Task, load_task

TaskLike = Task | str | Path | None


def _refs(path: str | Path, task: Task, wrench_topic: str | None, state_topic: str | None,
          report, labels: Labels | None = None) -> list[TrialRef]:
    """The trials found under ``path``. Raises FileNotFoundError when there are none."""
    refs = find_inputs([path], task, labels, wrench_topic, state_topic, report)
    if not refs:
        raise FileNotFoundError(nothing_found([path]))
    return refs


def load_trial_input(path: str | Path, task: TaskLike = None, wrench_topic: str | None = None,
                     state_topic: str | None = None, report=None,
                     labels: Labels | None = None) -> Trial:
    """The one trial at ``path``: a trial folder, a bag holding one trial, or ``<bag>#<n>``.

    Args:
        task: the task whose states, end states and topics the input is read by (default:
            the default task).
        wrench_topic, state_topic: a bag's topics instead of the task's.
        report: where the finder's warnings go (default: printed).
        labels: a labels file that labels the trial (its outcome and failure class).

    Raises:
        FileNotFoundError, NotADirectoryError: ``path`` is no input, or holds no trial (the
            message names the path and what would have counted).
        ValueError: ``path`` holds several trials (the message says how to give one).
        BagError: as :func:`~.bags.read_bag_trials`; LabelError: as
            :func:`~.sources.find_inputs` (``labels`` does not label the trial).
    """
    task = load_task(task)
    refs = _refs(path, task, wrench_topic, state_topic, report, labels)
    if len(refs) > 1:
        p = Path(path)
        one = (f"give one as {p}#1 .. {p}#{len(refs)}" if is_bag(p) else
               f"give one trial folder (e.g. {refs[0].path}) or <bag>#<n>")
        raise ValueError(f"{path} holds {len(refs)} trials; {one}")
    return refs[0].load(task)


def load_playback(path: str | Path, task: TaskLike = None, wrench_topic: str | None = None,
                  state_topic: str | None = None) -> Playback:
    """The one trial at ``path`` as a playback (:func:`load_trial_input`); a bag without the
    state topic as one playback of every sample (:func:`~.bags.read_bag`).

    Args:
        path, task, wrench_topic, state_topic: as :func:`load_trial_input`.

    Raises: as :func:`load_trial_input` and :func:`~.bags.read_bag`.
    """
    p = Path(path)
    if is_bag(p) and split_index(str(p))[1] is None:
        return read_bag(p, task, wrench_topic, state_topic)
    return playback_of(load_trial_input(p, task, wrench_topic, state_topic))


def load_playbacks(path: str | Path, task: TaskLike = None, wrench_topic: str | None = None,
                   state_topic: str | None = None) -> list[Playback]:
    """Every trial under ``path`` as playbacks, in the order every command finds them; the
    finder's warnings (skipped folders, bag notes) on the first.

    Args:
        path: a trial folder, dataset, bag, or a folder of them.
        task: the task (None: the default task).
        wrench_topic, state_topic: the bags' topic names instead of the task's.

    Raises:
        FileNotFoundError, NotADirectoryError: ``path`` is no input or holds no trial.
        BagError: as :func:`~.bags.read_bag_trials`.
    """
    task = load_task(task)
    warns: list[TrialWarning] = []
    plays = [playback_of(ref.load(task))
             for ref in _refs(path, task, wrench_topic, state_topic, warns.append)]
    plays[0].warnings.extend(warns)
    return plays


def convert(trial_path: str | Path, out: str | Path, task: TaskLike = None) -> Path:
    """Write one trial as a rosbag2 MCAP bag that ``ros2 bag play`` and every command read
    back with the same task: the task's wrench and state topics (``/wrench``,
    ``/controller_state`` for the default task), its first end state after the last sample,
    and ``/rcbht/trial``; stamps are the recorded times.

    Args:
        trial_path: the trial (:func:`load_playback`).
        out: the bag folder to create.
        task: the task (None: the default task).

    Returns:
        The bag's path.

    Raises: as :func:`load_playback` and :func:`~.bags.write_bag`.
    """
    task = load_task(task)
    rp = load_playback(trial_path, task)
    return write_bag(out, [rp], wrench_topic=bag_topic(task, "wrench"),
                     state_topic=bag_topic(task, "state"), trial_topic=TRIAL_TOPIC,
                     end_state=(task.end_states or (None,))[0], start=float(rp.t[0]))


def bag_topic(task: Task, kind: str) -> str:
    """The absolute name a bag records ``task``'s ``kind`` topic (``wrench``, ``state``) as."""
    return "/" + task.topics[kind].lstrip("/")
