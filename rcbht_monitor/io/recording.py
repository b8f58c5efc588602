"""The trial recorder's ROS-free core: the wrench and state messages as received in, one
rosbag2 bag per trial and a row of ``LABELS.csv`` for each out; live labels written into
that file (``rcbht_monitor/nodes/trial_recorder.py`` feeds it; docs/tasks.md, "Record your
trials").

- **Record time.** Each message is recorded at its publication time (the DDS source
  timestamp the node passes; the order in which the segmenter applies states to samples),
  made strictly increasing. Messages are held ``reorder`` seconds after they arrive and
  taken in that order, so a state published before a sample is recorded before it even
  when the two topics' messages arrive the other way round. Each message's bytes are
  written as received (header stamps and values untouched, no resampling).
- **Trials.** :class:`~.splitting.TrialSplitter` -- the rule :func:`~.bags.read_bag_trials`
  splits a bag by -- decides where each trial starts and ends; the idle timeout also ends
  a trial when no sample *arrives* for ``idle_timeout`` seconds. Messages outside a trial
  are not recorded (counted). A trial without a sample leaves no bag.
- **Bags.** ``<out>/<prefix><YYYYmmdd-HHMMSS-mmm>`` (local start time; ``-2``, ``-3`` ...
  when taken: nothing is overwritten) in ``ros2 bag record``'s layout (:func:`~.bags.open_bag`);
  each closes when its trial ends, so it is complete and readable then.
- **LABELS.csv** (``trial,outcome,failure_class,note``, the format :mod:`.labels` reads):
  one row per bag, appended as its trial ends, the outcome empty; ``note`` says how a
  trial ended when not by an end state (``incomplete: ...`` when the recorder stopped during
  it). The file is re-read before every change and replaced atomically, so edits made by
  hand between two changes stay.
- **Live labels** (:meth:`TrialRecorder.label`): ``success``, ``failure`` or
  ``failure:<class>`` fills in the outcome of the last trial that ended -- also while the
  next one runs -- once; ``<label>@<trial>`` that of the named trial this recorder wrote
  instead. A second label for a trial, a malformed one, one before any trial ended, for a
  trial not written (yet) or for a row already filled in by hand raises
  :class:`LabelRejectedError`.
"""

from __future__ import annotations

import csv
import heapq
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rcbht_monitor.io.bags import add_topics, open_bag
from rcbht_monitor.io.labels import HEADERS
from rcbht_monitor.io.splitting import END, IDLE, RESTART, OpenTrial, TrialSplitter
from rcbht_monitor.io.trials import OUTCOMES
from rcbht_monitor.taxonomy.task import MAX_NAME, Task

LABELS_FILE = "LABELS.csv"
STATE, WRENCH = 0, 1  # message kinds; among equal record times a state goes first
STOPPED = "stopped"
TRIAL_SEP = "@"  # <label>@<trial>: a label for a named trial


class LabelRejectedError(ValueError):
    """A live label that is not taken; ``reason`` is a short token (for the counters)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


def split_label(text: str) -> tuple[str, str | None]:
    """``"failure:jammed @ trial-1"`` -> ``("failure:jammed ", "trial-1")`` (at the first
    ``@``: a failure class holds none); no ``@`` -> ``(text, None)``. Raises
    :class:`LabelRejectedError` (``malformed``) for an empty trial name."""
    words, sep, trial = text.partition(TRIAL_SEP)
    if not sep:
        return text, None
    if not trial.strip():
        raise LabelRejectedError("malformed", f"{text[:80]!r}: no trial name after {TRIAL_SEP}")
    return words, trial.strip()


def parse_label(text: str) -> tuple[str, str | None]:
    """``"failure:jammed"`` -> ``("failure", "jammed")``; ``" Success "`` -> ``("success",
    None)``. Raises :class:`LabelRejectedError` (``malformed``) for anything else."""
    outcome, sep, fclass = text.strip().partition(":")
    outcome, fclass = outcome.strip().lower(), fclass.strip()
    why = None
    if outcome not in OUTCOMES:
        why = f"{text[:80]!r} is not success, failure or failure:<class>"
    elif sep and not fclass:
        why = f"{text[:80]!r}: an empty failure class"
    elif fclass and outcome != "failure":
        why = f"{text[:80]!r}: a failure class is for failures only"
    elif len(fclass) > MAX_NAME or not fclass.isprintable() or TRIAL_SEP in fclass:
        why = f"{text[:80]!r}: a failure class is at most {MAX_NAME} printable characters, " \
              f"no {TRIAL_SEP}"
    if why:
        raise LabelRejectedError("malformed", why)
    return outcome, fclass or None


@dataclass
class Recorded:
    """A trial written: its bag, its ``LABELS.csv`` row, what it holds, how it ended."""

    bag: Path
    row: str
    samples: int
    states: list[str]
    note: str
    complete: bool
    label: str | None = None  # the live label it got


@dataclass
class _Bag:
    """The running trial's bag."""

    path: Path
    writer: object
    wrench: object
    state: object
    unknown: list[str]


class TrialRecorder:
    """Messages in (:meth:`take`, then :meth:`tick` often), bags and LABELS.csv rows out.

    Raises (at construction):
        ValueError: ``out/LABELS.csv`` exists and is no labels file.
    """

    def __init__(self, out: str | Path, task: Task, wrench_topic: str, state_topic: str,
                 reorder: float = 0.2, prefix: str = "trial-",
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.out, self.task, self.prefix, self.clock = Path(out), task, prefix, clock
        self.topics = (wrench_topic, state_topic)
        self.reorder = reorder
        self.out.mkdir(parents=True, exist_ok=True)
        self.csv = self.out / LABELS_FILE
        self._read_rows()  # refuse a foreign file now, not at the first trial's end
        self.splitter = TrialSplitter(task)
        self.held: list[tuple] = []
        self.seq = self.samples_seen = 0
        self.last_log = 0
        self.last_wrench: float | None = None  # arrival of the newest sample
        self.bag: _Bag | None = None
        self.last: Recorded | None = None
        self.written: dict[str, Recorded] = {}  # every trial written, by its row
        self.finished: list[Recorded] = []  # ended since the caller last cleared it
        self.counts = {"samples": 0, "states": 0, "outside": 0, "late": 0, "empty": 0}

    # ------------------------------------------------------------------ messages
    def take(self, kind: int, log_ns: int, data: bytes, text: str | None = None) -> None:
        """A message as received.

        Args:
            kind: :data:`STATE` or :data:`WRENCH`.
            log_ns: its publication time (ns).
            data: its serialised bytes.
            text: a state message's text.
        """
        now = self.clock()
        self.seq += 1
        heapq.heappush(self.held, (log_ns, kind, self.seq, now, data, text))
        if kind == WRENCH:
            self.last_wrench = now

    def tick(self) -> None:
        """Record the messages held long enough, in record order; end a trial whose
        samples stopped arriving ``idle_timeout`` ago."""
        due = self.clock() - self.reorder
        while self.held and self.held[0][3] <= due:
            self._record(heapq.heappop(self.held))
        if self.splitter.current is not None and self.last_wrench is not None and \
                self.clock() - self.last_wrench > self.task.idle_timeout:
            self._finish(self.splitter.finish(IDLE))

    def stop(self) -> None:
        """Record every message held, then end the running trial as incomplete."""
        while self.held:
            self._record(heapq.heappop(self.held))
        trial = self.splitter.finish(STOPPED)
        if trial is not None:
            self._finish(trial)

    @property
    def running(self) -> bool:
        return self.splitter.current is not None

    def _record(self, held: tuple) -> None:
        log_ns, kind, _, _, data, text = held
        if log_ns < self.last_log:
            self.counts["late"] += 1  # arrived after the reorder window: recorded now
        log = self.last_log = max(log_ns, self.last_log + 1)
        if kind == WRENCH:
            step = self.splitter.sample(log, self.samples_seen)
            self.samples_seen += 1
        else:
            step = self.splitter.state(log, text or "")
        closed, trial = step.closed, step.trial
        if closed is not None and closed is not trial:
            self._finish(closed)
        if step.started:
            self._open(log)
        if trial is None or self.bag is None:
            self.counts["outside"] += 1
        else:
            b = self.bag
            b.writer.write(b.wrench if kind == WRENCH else b.state, log, data)
            self.counts["samples" if kind == WRENCH else "states"] += 1
            if step.unknown is not None:
                b.unknown.append(step.unknown)
        if closed is not None and closed is trial:
            self._finish(closed)

    # ---------------------------------------------------------------------- bags
    def _open(self, log_ns: int) -> None:
        secs, ns = divmod(log_ns, 1_000_000_000)
        stem = f"{self.prefix}{time.strftime('%Y%m%d-%H%M%S', time.localtime(secs))}-" \
               f"{ns // 1_000_000:03d}"
        path, n = self.out / stem, 1
        while path.exists():  # never overwrite
            n += 1
            path = self.out / f"{stem}-{n}"
        writer = open_bag(path, "mcap")
        wrench, state = add_topics(writer, *self.topics)
        self.bag = _Bag(path, writer, wrench, state, [])

    def _finish(self, trial: OpenTrial | None) -> None:
        bag, self.bag = self.bag, None
        if trial is None or bag is None:
            return
        bag.writer.close()
        if not trial.samples:  # only state messages: no trial to learn from
            for f in bag.path.iterdir():
                f.unlink()
            bag.path.rmdir()
            self.counts["empty"] += 1
            return
        rec = Recorded(bag.path, bag.path.name, len(trial.samples),
                       [s for _, s in trial.states], self._note(trial, bag.unknown),
                       trial.ended != STOPPED)
        rows = self._read_rows()
        rows.append([rec.row, "", "", rec.note])
        self._write_rows(rows)
        self.last = self.written[rec.row] = rec
        self.finished.append(rec)

    def _note(self, trial: OpenTrial, unknown: list[str]) -> str:
        notes = {IDLE: f"ended by the idle timeout ({self.task.idle_timeout:g} s without a "
                       "sample)",
                 RESTART: f"ended by {self.task.states[0]} (the next trial)",
                 STOPPED: f"incomplete: the recorder stopped during {trial.last}"}
        note = "" if trial.ended.startswith(END) else notes.get(trial.ended, trial.ended)
        if unknown:
            names = ", ".join(sorted({repr(u[:64]) for u in unknown}))
            note += ("; " if note else "") + f"states outside the task: {names} (rcbht " \
                "train refuses this bag until the task file names them)"
        return note

    # -------------------------------------------------------------------- labels
    def label(self, text: str) -> Recorded:
        """Write a live label (``success|failure[:class][@trial]``) into the row of the last
        trial that ended, or of the named one. Raises :class:`LabelRejectedError` (module
        docstring)."""
        words, named = split_label(text)
        outcome, fclass = parse_label(words)
        shown = text.strip()
        rec = self._labelled_trial(named, shown)
        if rec.label is not None:
            raise LabelRejectedError("twice", f"label {shown!r}: {rec.row} is labelled "
                                f"{rec.label!r} already (a trial takes one label; edit "
                                f"{self.csv} to change it)")
        rows = self._read_rows()
        row = next((r for r in rows if r[0] == rec.row), None)
        if row is None:
            raise LabelRejectedError("no-row", f"label {shown!r}: {self.csv} has no row "
                                f"{rec.row} any more")
        if row[1]:
            raise LabelRejectedError("labelled-in-csv", f"label {shown!r}: {rec.row} is "
                                f"labelled {row[1]!r} in {self.csv} already")
        row[1], row[2] = outcome, fclass or ""
        self._write_rows(rows)
        rec.label = f"{outcome}:{fclass}" if fclass else outcome
        return rec

    def _labelled_trial(self, named: str | None, shown: str) -> Recorded:
        """The trial a label is for: the named one, else the last that ended."""
        if named is None:
            if self.last is None:
                raise LabelRejectedError("no-trial", f"label {shown!r}: no trial has ended yet")
            return self.last
        rec = self.written.get(named)
        if rec is None:
            running = f"; {self.bag.path.name} is running (labelled once it ended)" \
                if self.bag is not None else ""
            raise LabelRejectedError("no-row", f"label {shown!r}: this recorder wrote no "
                                     f"trial {named[:80]!r}{running} (an earlier session's: "
                                     f"edit {self.csv})")
        return rec

    # ----------------------------------------------------------------- the CSV
    def _read_rows(self) -> list[list[str]]:
        """The rows of LABELS.csv, each padded to four cells (none when absent)."""
        if not self.csv.exists():
            return []
        with self.csv.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = tuple(h.strip().lower() for h in next(reader, []))
            if header not in HEADERS:
                raise ValueError(f"{self.csv} exists and is no labels file (header "
                                 f"{','.join(header) or 'empty'}); record into another folder")
            return [(cells + [""] * 4)[:4] for cells in reader if any(c.strip() for c in cells)]

    def _write_rows(self, rows: list[list[str]]) -> None:
        tmp = self.csv.with_name(f".{self.csv.name}.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh, lineterminator="\n")
            writer.writerow(HEADERS[2])
            writer.writerows(rows)
        os.replace(tmp, self.csv)
