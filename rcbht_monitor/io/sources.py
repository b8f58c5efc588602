"""Where every command's trials come from: HIRO trial folders, dataset folders, folders of
datasets, rosbag2 bags (folders or ``.mcap`` / ``.db3`` files) and folders of bags, optionally
with a labels file (:mod:`.labels`).

:func:`find_inputs` lists the trials as :class:`TrialRef` (a bag is split into its trials
while it is found: :func:`~.bags.read_bag_trials`); :meth:`TrialRef.load` gives the
:class:`~.trials.Trial`, labelled.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

from rcbht_monitor.io.bags import is_bag, read_bag_trials
from rcbht_monitor.io.labels import Label, LabelError, Labels, relative, split_index
from rcbht_monitor.io.trials import (
    STATE_FILES,
    TORQUES,
    TRIAL_FOLDER,
    Trial,
    TrialWarning,
    load_trial,
    named_failure_class,
    outcome_from_name,
    require_folder,
)
from rcbht_monitor.taxonomy.task import Task, load_task

INPUTS = (f"{TRIAL_FOLDER}, or a dataset folder of trial folders, or a rosbag2 bag (a folder "
          "holding metadata.yaml, or a .mcap / .db3 file), or a folder of bags")
LOOKED_FOR = (f"looked for trial folders with {TORQUES} + {STATE_FILES[0]}, bag directories "
              "with metadata.yaml, .mcap / .db3 files, and <bag>#<n> for a bag's n-th trial")


def nothing_found(paths: Iterable[str | Path]) -> str:
    """The error text for input paths under which no trial was found: each path (with what
    a folder holds), and what would have counted."""
    names = []
    for p in map(Path, paths):
        held = sorted(c.name for c in p.iterdir()) if p.is_dir() else []
        more = f", ... ({len(held) - 8} more)" if len(held) > 8 else ""
        names.append(f"{p} (holding {', '.join(held[:8]) or 'nothing'}{more})"
                     if p.is_dir() else str(p))
    return f"no trials under {'; '.join(names) or '(no path given)'}: {LOOKED_FOR}"


@dataclass
class TrialRef:
    """One trial found: a HIRO trial folder (``index`` None), or the ``index``-th trial of the
    bag at ``path`` (``trial``: read when the bag was split); ``outcome`` and
    ``failure_class`` from a labels file, if any."""

    path: Path
    index: int | None = None
    trial: Trial | None = None
    outcome: str | None = None
    failure_class: str | None = None

    @property
    def key(self) -> tuple[Path, int | None]:
        """What identifies the trial (and a labels row): the resolved path and index."""
        return self.path.resolve(), self.index

    def label(self, base: Path) -> str:
        """Its ``trial`` column in a labels file in ``base`` (``<path>#<n>`` for a bag)."""
        rel = relative(self.path, base)
        return rel if self.index is None else f"{rel}#{self.index}"

    def named_outcome(self) -> str | None:
        """The outcome its name gives (a HIRO dataset name, a converted bag's trial name)."""
        if self.trial is not None:
            return self.trial.outcome
        return outcome_from_name(self.path.resolve().parent.name)

    def load(self, task: Task | None = None, outcome: str | None = None) -> Trial:
        """The trial with its labels (``outcome``: overrides every other outcome).

        Raises: as :func:`~.trials.load_trial` for a folder.
        """
        trial = replace(self.trial) if self.trial is not None else \
            load_trial(self.path, task=task)
        trial.outcome = outcome or self.outcome or trial.outcome
        trial.failure_class = self.failure_class or trial.failure_class
        return trial


class _Finder:
    """Walks input paths; splits each bag once."""

    def __init__(self, task: Task, wrench_topic: str | None, state_topic: str | None,
                 report: Callable[[TrialWarning], None]) -> None:
        self.task, self.report = task, report
        self.topics = (wrench_topic, state_topic)
        self.bags: dict[Path, list[TrialRef]] = {}

    def find(self, root: Path) -> list[TrialRef]:
        """The trials under ``root`` (``<bag>#<n>``: the bag's n-th trial). Raises as
        :func:`require_folder` for a non-input, FileNotFoundError for a ``#n`` beyond the
        bag's trials."""
        bag, index = split_index(str(root))
        if index is not None and not root.exists() and is_bag(Path(bag)):
            trials = self._refs(_bag_folder(Path(bag)))
            if not 1 <= index <= len(trials):
                raise FileNotFoundError(f"{root}: the bag holds {len(trials)} trial(s), "
                                        f"numbered from 1")
            return [trials[index - 1]]
        if index is not None and not root.exists() and Path(bag).exists():
            raise FileNotFoundError(f"{root}: #{index} selects the n-th trial of a rosbag2 "
                                    f"bag, and {bag} is no bag (a folder holding "
                                    "metadata.yaml, or a .mcap / .db3 file)")
        if not is_bag(root):
            require_folder(root, INPUTS)
        found: list[Path] = []
        skipped: list[TrialWarning] = []
        _walk(root, found, skipped)
        for w in skipped:
            self.report(w)
        return [ref for p in found for ref in self._refs(p)]

    def _refs(self, path: Path) -> list[TrialRef]:
        if not is_bag(path):
            return [TrialRef(path)]
        key = path.resolve()
        if key not in self.bags:
            trials, warns = read_bag_trials(path, self.task, *self.topics)
            for w in warns:
                self.report(w)
            self.bags[key] = [TrialRef(path, n, t) for n, t in enumerate(trials, start=1)]
        return self.bags[key]


def _bag_folder(bag: Path) -> Path:
    """A bag as one path: its folder, also when given as the storage file inside it."""
    return bag.parent if is_bag(bag.parent) else bag


def _walk(root: Path, found: list[Path], skipped: list[TrialWarning]) -> None:
    """Append the trial folders and bags under ``root`` (sorted) to ``found``; a warning
    for each sub-folder holding neither."""
    if is_bag(root):
        found.append(_bag_folder(root))
        return
    if (root / TORQUES).is_file():
        found.append(root)
        return
    for sub in sorted(root.iterdir()):
        if sub.name.startswith(".") or (sub.is_file() and not is_bag(sub)):
            continue
        before, inner = len(found), []
        _walk(sub, found, inner)
        if len(found) > before:
            skipped += inner
        elif sub.is_dir():
            names = ", ".join(sorted(p.name for p in sub.iterdir())) or "nothing"
            skipped.append(TrialWarning(f"{root.name}/{sub.name}", "no-torques",
                                        f"skipped: no {TORQUES} (found: {names})"))


def find_inputs(paths: Iterable[str | Path], task: Task | str | Path | None = None,
                labels: Labels | None = None, wrench_topic: str | None = None,
                state_topic: str | None = None,
                report: Callable[[TrialWarning], None] | None = None,
                require_outcome: bool = False) -> list[TrialRef]:
    """Every trial under ``paths`` (in order, each once), labelled by ``labels``.

    Args:
        paths: trial folders, datasets, bags, folders of them (none: with ``labels``, the
            labelled trials).
        task: the task whose states and topics split the bags (None: the default task).
        labels: the labels file's rows: with ``paths``, every trial under them must be
            labelled.
        wrench_topic, state_topic: the bags' topic names instead of the task's.
        report: receives the warnings (skipped folders, bag notes); None: printed.
        require_outcome: every labelled trial must have an outcome.

    Raises:
        FileNotFoundError, NotADirectoryError: a path that is no input (as
            :func:`~.trials.require_folder`).
        BagError: a bag that cannot be split (:func:`~.bags.read_bag_trials`).
        LabelError: a labels row naming no trial (a missing path, a ``#n`` beyond the bag's
            trials or on a folder), a trial labelled by two rows, or a trial found under
            ``paths`` that no row labels (or, with ``require_outcome``, with no outcome).
    """
    finder = _Finder(load_task(task), wrench_topic, state_topic, report or print)
    refs: list[TrialRef] = []
    for p in paths:
        refs += finder.find(Path(p))
    if labels is None:
        return _unique(refs)
    by_key = _expand(labels, finder)
    if not refs:
        refs = [ref for ref, _ in by_key.values()]
    missing = [r for r in _unique(refs) if r.key not in by_key]
    if missing:
        rows = "\n".join(f"  {r.label(labels.base)},{r.named_outcome() or 'success|failure'}"
                         for r in missing[:5])
        more = f"\n  ... ({len(missing) - 5} more)" if len(missing) > 5 else ""
        raise LabelError(f"{len(missing)} trial(s) found but not labelled in {labels.file}, "
                         f"e.g. {missing[0].label(labels.base)}; add a row for each:\n{rows}"
                         f"{more}\n(rcbht labels PATHS -o NEW.csv lists every trial found)")
    out = []
    for r in _unique(refs):
        ref, label = by_key[r.key]
        if require_outcome and label.outcome is None:
            raise LabelError(f"{labels.where(label)}: no outcome; write success or failure")
        out.append(replace(r, trial=r.trial or ref.trial, outcome=label.outcome,
                           failure_class=label.failure_class))
    return out


def _expand(labels: Labels, finder: _Finder) -> dict[tuple[Path, int | None],
                                                    tuple[TrialRef, Label]]:
    """Each labelled trial's key -> (its reference, its row)."""
    out: dict[tuple[Path, int | None], tuple[TrialRef, Label]] = {}
    for label in labels.rows:
        where = labels.where(label)
        if not label.path.exists():
            raise LabelError(f"{where}: no such trial ({label.path} does not exist)")
        try:
            found = finder.find(label.path)
        except (FileNotFoundError, NotADirectoryError) as exc:
            raise LabelError(f"{where}: {exc}") from None
        if label.index is not None:
            if not is_bag(label.path):
                raise LabelError(f"{where}: #{label.index} selects a trial of a bag; "
                                 f"{label.path} is no bag")
            if label.index > len(found):
                raise LabelError(f"{where}: the bag has {len(found)} trial(s), no "
                                 f"#{label.index}")
            found = [found[label.index - 1]]
        if not found:
            raise LabelError(f"{where}: no trial found there")
        for ref in found:
            if ref.key in out:
                raise LabelError(f"{where}: {ref.label(labels.base)} is labelled by line "
                                 f"{out[ref.key][1].row} too")
            out[ref.key] = (ref, label)
    return out


def _unique(refs: list[TrialRef]) -> list[TrialRef]:
    seen: set[tuple[Path, int | None]] = set()
    out = []
    for r in refs:
        if r.key not in seen:
            seen.add(r.key)
            out.append(r)
    return out


def template_rows(refs: list[TrialRef], base: Path) -> list[tuple[str, str | None, str | None]]:
    """Rows of a labels template: outcome and failure class prefilled where the trial's
    name gives them (HIRO dataset names, SIM deviation names), else empty.

    Args:
        refs: the trials.
        base: the folder of the labels file (the rows' paths are relative to it).
    """
    rows = []
    for r in refs:
        outcome = r.named_outcome()
        name = r.trial.name if r.trial is not None else r.path.name
        fclass = named_failure_class(name) if outcome == "failure" else None
        rows.append((r.label(base), outcome, fclass))
    return rows
