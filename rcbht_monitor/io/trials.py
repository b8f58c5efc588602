"""Reading HIRO trial folders and datasets: wrench samples, state times, outcome, deviation.

Every anomaly of the recorded data is handled and reported as a :class:`TrialWarning` naming
the trial; a malformed file raises :class:`TrialFormatError` naming the file and line.
"""

from __future__ import annotations

import re
import warnings as _warnings
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from rcbht_monitor.taxonomy.task import Task, load_task

TORQUES = "R_Torques.dat"
STATE_FILES = ("R_State.dat", "State.dat")
OUTCOMES = ("success", "failure")
_DEVIATION = re.compile(r"^(?:XX|FC)((?:[+-][xyr]\d*\.?\d+)*)$")
_TERM = re.compile(r"([+-])([xyr])(\d*\.?\d+)")


class TrialFormatError(ValueError):
    """A trial file that cannot be read; the message names the file and line."""


@dataclass(frozen=True)
class TrialWarning:
    """An anomaly of a trial that was handled; ``code`` is stable, ``message`` explains."""

    trial: str
    code: str
    message: str
    severity: str = "warning"  # "info": a harmless format detail (CRLF, trailing blanks)

    def __str__(self) -> str:
        return f"{self.trial}: {self.message} [{self.code}]"


@dataclass(frozen=True)
class Deviation:
    """The goal-pose offset of a SIM failure, parsed from its name (``XX+x..-y..+r..``)."""

    x: float | None = None
    y: float | None = None
    r: float | None = None

    @property
    def pattern(self) -> str:
        """The sign pattern, e.g. ``+x-y+r`` ("" for ``XX`` alone): the failure class."""
        out = ""
        for axis in ("x", "y", "r"):
            v = getattr(self, axis)
            if v is not None:
                out += ("-" if v < 0 else "+") + axis
        return out


def parse_deviation(name: str) -> Deviation | None:
    """``XX+x0.0075-y0.0085+r0.08725`` -> signs and magnitudes; None for other names."""
    m = _DEVIATION.match(name)
    if not m:
        return None
    vals: dict[str, float] = {}
    for sign, axis, mag in _TERM.findall(m.group(1)):
        vals[axis] = float(mag) * (-1.0 if sign == "-" else 1.0)
    return Deviation(**vals)


def named_failure_class(name: str) -> str | None:
    """The failure class a SIM failure's name gives: its deviation pattern (``"XX"``: no
    offset recorded); None for other names."""
    dev = parse_deviation(name)
    return None if dev is None else dev.pattern or "XX"


def outcome_from_name(dataset: str) -> str | None:
    """``*_SUCCESS*`` -> success; ``*_ERROR*`` or ``*FAIL*`` -> failure; else None."""
    upper = dataset.upper()
    if "_SUCCESS" in upper:
        return "success"
    if "_ERROR" in upper or "FAIL" in upper:
        return "failure"
    return None


@dataclass
class Trial:
    """One recorded assembly: samples ``t`` (n,), ``wrench`` (n, 6), the start time of each
    state (``state_entries``, in the order of ``state_names``: the task's states for a HIRO
    folder, the names announced for a bag; None: the default task's states)."""

    name: str
    dataset: str
    path: Path | None
    t: np.ndarray
    wrench: np.ndarray
    state_entries: list[float]
    outcome: str | None = None
    warnings: list[TrialWarning] = field(default_factory=list)
    state_names: tuple[str, ...] | None = None
    failure_class: str | None = None  # given by a labels file (None: from the name, if any)
    period: float | None = None  # set by :func:`at_period`: the samples are at this period

    @property
    def names(self) -> tuple[str, ...]:
        """The name of each state entry (beyond them: ``state<k>``, never reached)."""
        return self.state_names if self.state_names is not None else load_task().states

    @property
    def id(self) -> str:
        return f"{self.dataset}/{self.name}" if self.dataset else self.name

    @property
    def deviation(self) -> Deviation | None:
        return parse_deviation(self.name)

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    def states(self) -> list[tuple[str, float]]:
        """State transitions as recorded (start times, possibly beyond the data)."""
        entries = self.state_entries or [float(self.t[0])]
        names = self.names
        return [(names[k] if k < len(names) else f"state{k}", v) for k, v in enumerate(entries)]

    def state_vector(self) -> list[float]:
        """The original's state vector: the entries plus the last data time when it differs."""
        sd = [v for _, v in self.states()]
        if len(sd) == len(self.names) + 1:  # the original's end entry: the data end
            sd[-1] = self.t_end
        elif sd[-1] != self.t_end:
            sd.append(self.t_end)
        return sd

    def intervals(self) -> list[tuple[str, float, float]]:
        """``(state, start, end)`` of every state the trial reached inside its data."""
        sd = self.state_vector()
        names = [n for n, _ in self.states()] + [f"state{k}" for k in range(len(sd))]
        out = []
        for k in range(len(sd) - 1):
            lo, hi = sd[k], sd[k + 1]
            if lo <= self.t_end and lo <= hi:
                out.append((names[k], lo, min(hi, self.t_end)))
        return out

    def reached_states(self) -> list[tuple[str, float]]:
        """The states a live controller would announce: those starting at or before the last
        sample, each at the time of its first sample (the first sample at or after the
        recorded start), so offline and online agree on which samples a state holds."""
        out = []
        for name, v in self.states()[:len(self.names)]:
            if v <= self.t_end:
                k = int(np.searchsorted(self.t, v, side="left"))
                out.append((name, float(self.t[k])))
        return sorted(out, key=lambda s: s[1])  # the order a live controller announces them


def at_period(trial: Trial, period: float) -> Trial:
    """``trial`` brought to the sample ``period`` (s) as the online segmenter does it
    (:mod:`rcbht_monitor.taxonomy.resample`: bins broken where a reached state starts,
    :meth:`~rcbht_monitor.taxonomy.resample.Resampler.break_bin`); its
    samples unchanged when it is at the period already (one sample per bin). The result
    records ``period``: bringing it to the period again returns it as is.

    Raises:
        EncoderInputError: a sample the resampler refuses.
    """
    from rcbht_monitor.taxonomy.resample import Resampler

    if trial.period == period:
        return trial
    p_ns = int(round(period * 1e9))
    ns = np.round(trial.t * 1e9).astype(np.int64)
    bins = (ns - ns[0] + p_ns // 2) // p_ns
    if len(ns) < 2 or bool((np.diff(bins) > 0).all()):
        return replace(trial, period=period)
    breaks = {int(np.searchsorted(trial.t, v, side="left")) for _, v in trial.reached_states()}
    rs = Resampler(p_ns)
    out: list[tuple[int, list[float]]] = []
    for k in range(len(ns)):
        if k in breaks:
            out += rs.break_bin()
        out += rs.push(int(ns[k]), trial.wrench[k].tolist())
    out += rs.flush()
    t = np.array([s for s, _ in out], dtype=np.int64) / 1e9
    return replace(trial, t=t, wrench=np.array([y for _, y in out], float), period=period)


# ------------------------------------------------------------------------------- parsing

def _read_text(path: Path) -> tuple[str, bool]:
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise TrialFormatError(f"{path}: not a text file ({exc})") from None
    return text.replace("\r\n", "\n").replace("\r", "\n"), b"\r\n" in raw


def read_torques(path: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Parse ``R_Torques.dat`` (7 columns ``t Fx Fy Fz Mx My Mz``); returns t, wrench, notes."""
    text, crlf = _read_text(path)
    notes = ["CRLF line endings"] if crlf else []
    rows: list[list[float]] = []
    trailing = False
    for lineno, line in enumerate(text.split("\n"), start=1):
        parts = line.split()
        if not parts:
            continue
        trailing = trailing or line != line.rstrip()
        if len(parts) != 7:
            raise TrialFormatError(f"{path}:{lineno}: expected 7 columns (t Fx Fy Fz Mx My Mz), "
                                   f"got {len(parts)}")
        try:
            row = [float(p) for p in parts]
        except ValueError:
            raise TrialFormatError(f"{path}:{lineno}: non-numeric value in {line.strip()!r}") \
                from None
        if not all(np.isfinite(row)):
            raise TrialFormatError(f"{path}:{lineno}: non-finite value in {line.strip()!r}")
        if rows and row[0] <= rows[-1][0]:
            raise TrialFormatError(f"{path}:{lineno}: time {row[0]} does not increase "
                                   f"(previous {rows[-1][0]})")
        rows.append(row)
    if not rows:
        raise TrialFormatError(f"{path}: no samples")
    if trailing:
        notes.append("trailing blanks at line ends")
    data = np.asarray(rows)
    # times on the nanosecond grid of ROS stamps, so replayed stamps give back the same floats
    t = np.round(data[:, 0] * 1e9) / 1e9
    return t, data[:, 1:].copy(), notes


def read_states(path: Path) -> tuple[list[float], bool]:
    """Parse a state file: one start time per line; returns entries and CRLF flag."""
    text, crlf = _read_text(path)
    out = []
    for lineno, line in enumerate(text.split("\n"), start=1):
        s = line.strip()
        if not s:
            continue
        try:
            v = float(s)
        except ValueError:
            raise TrialFormatError(f"{path}:{lineno}: not a time in seconds: {s!r}") from None
        if not np.isfinite(v):
            raise TrialFormatError(f"{path}:{lineno}: not a finite time: {s!r}")
        out.append(v)
    return out, crlf


def _state_warnings(trial: Trial) -> list[TrialWarning]:
    out = []
    entries, end = trial.state_entries, trial.t_end
    names = [n for n, _ in trial.states()]
    for k, (name, v) in enumerate(zip(names, entries)):
        if v > end:
            out.append(TrialWarning(trial.id, "state-after-data",
                                    f"{name} start {v:g} s lies after the data end ({end:g} s); "
                                    "it is never reached"))
        elif v == end and k > 0:
            out.append(TrialWarning(trial.id, "state-at-data-end",
                                    f"{name} starts at the last sample ({v:g} s): zero length"))
    for k in range(1, len(entries)):
        if entries[k] < entries[k - 1]:
            out.append(TrialWarning(trial.id, "state-not-monotonic",
                                    f"state times go backwards: {entries}"))
            break
        if entries[k] == entries[k - 1]:
            out.append(TrialWarning(trial.id, "state-zero-length",
                                    f"{names[k - 1]} and {names[k]} start at the same time "
                                    f"({entries[k]:g} s): {names[k - 1]} has no samples"))
        if 0 < entries[k] - entries[k - 1] <= 0.0051 and entries[k] <= end:
            ms = 1000 * (entries[k] - entries[k - 1])
            out.append(TrialWarning(trial.id, "short-state",
                                    f"{names[k - 1]} lasts {ms:.0f} ms (a degenerate transition)"))
    used = trial.names
    if len(entries) > len(used):
        out.append(TrialWarning(trial.id, "extra-states",
                                f"{len(entries)} state entries: only the first {len(used)} "
                                f"({', '.join(used)}) are used"))
    if entries and entries[0] != 0.0:
        out.append(TrialWarning(trial.id, "approach-not-at-zero",
                                f"the first state starts at {entries[0]:g} s, not 0"))
    return out


TRIAL_FOLDER = f"a trial folder holding {TORQUES} and {STATE_FILES[0]}"


def require_folder(path: Path, expected: str = TRIAL_FOLDER) -> None:
    """Check that ``path`` is a folder.

    Raises:
        NotADirectoryError: ``path`` is a file; the message says what is ``expected``
            instead (and names the trial folder when the file is one of a trial's files).
        FileNotFoundError: nothing exists at ``path``.
    """
    if path.is_dir():
        return
    if not path.exists():
        raise FileNotFoundError(f"{path} not found; expected {expected}")
    hint = ""
    if path.name in (TORQUES, *STATE_FILES):
        hint = f" (give {path.parent}, the trial folder this {path.name} belongs to)"
    raise NotADirectoryError(f"{path} is a file; expected {expected}{hint}")


def load_trial(path: str | Path, dataset: str | None = None, outcome: str | None = None,
               task: Task | None = None) -> Trial:
    """Load a trial folder (the k-th line of its state file starts the k-th state).

    Args:
        path: the trial folder.
        dataset: its dataset's name (None: the parent folder's).
        outcome: overrides the one taken from the dataset name.
        task: the task whose states the state file starts (None: the default task).

    Raises:
        FileNotFoundError, NotADirectoryError: ``path`` is no folder, or has no R_Torques.dat.
        TrialFormatError: a trial file cannot be parsed (the message names file and line).
    """
    folder = Path(path)
    require_folder(folder)
    dataset = folder.resolve().parent.name if dataset is None else dataset
    trial_id = f"{dataset}/{folder.name}"
    torques = folder / TORQUES
    if not torques.is_file():
        others = sorted(p.name for p in folder.iterdir())
        raise FileNotFoundError(f"{trial_id}: no {TORQUES} in {folder} (found: "
                                f"{', '.join(others) or 'nothing'})")
    t, wrench, notes = read_torques(torques)
    warns = [TrialWarning(trial_id, "torques-format", f"{TORQUES}: {n}", "info") for n in notes]
    entries: list[float] = []
    state_file = next((folder / s for s in STATE_FILES if (folder / s).is_file()), None)
    if state_file is None:
        warns.append(TrialWarning(trial_id, "no-state-file",
                                  "no R_State.dat or State.dat: the whole trial is Approach"))
    else:
        entries, crlf = read_states(state_file)
        if state_file.name != STATE_FILES[0]:
            warns.append(TrialWarning(trial_id, "state-dat", f"states read from {state_file.name} "
                                      "(the original reads only R_State.dat)"))
        if crlf:
            warns.append(TrialWarning(trial_id, "state-format",
                                      f"{state_file.name}: CRLF line endings", "info"))
        if not entries:
            warns.append(TrialWarning(trial_id, "empty-state-file",
                                      f"{state_file.name} is empty: the whole trial is Approach "
                                      "(the original stops on this trial)"))
    if outcome is not None and outcome not in OUTCOMES:
        raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
    trial = Trial(folder.name, dataset, folder, t, wrench, entries,
                  outcome or outcome_from_name(dataset), state_names=load_task(task).states)
    warns.extend(_state_warnings(trial))
    if trial.outcome is None:
        warns.append(TrialWarning(trial_id, "unknown-outcome",
                                  f"dataset name {dataset!r} gives no outcome (_SUCCESS, _ERROR "
                                  "or FAIL); pass one explicitly"))
    trial.warnings = warns
    return trial


def find_trials(root: str | Path) -> tuple[list[Path], list[TrialWarning]]:
    """Trial folders under ``root`` (a trial, a dataset, or a folder of datasets), sorted,
    and a warning for each folder skipped. Raises as :func:`require_folder` when ``root``
    is no folder."""
    root = Path(root)
    require_folder(root, f"{TRIAL_FOLDER}, or a dataset folder of trial folders")
    if (root / TORQUES).is_file():
        return [root], []
    found: list[Path] = []
    skipped: list[TrialWarning] = []
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        if (sub / TORQUES).is_file():
            found.append(sub)
        elif any((d / TORQUES).is_file() for d in sub.iterdir() if d.is_dir()):
            more, skip = find_trials(sub)
            found += more
            skipped += skip
        else:
            names = ", ".join(sorted(p.name for p in sub.iterdir())) or "nothing"
            skipped.append(TrialWarning(f"{root.name}/{sub.name}", "no-torques",
                                        f"skipped: no {TORQUES} (found: {names})"))
    return found, skipped


def iter_trials(paths: list[str | Path], outcome: str | None = None,
                report=None) -> Iterator[Trial]:
    """Load the trials of every path.

    Args:
        paths: trial or dataset folders.
        outcome: overrides every trial's outcome (None: from the dataset names).
        report: receives the warnings (None: issued as Python warnings).
    """
    report = report or (lambda w: _warnings.warn(str(w), stacklevel=3))
    for p in paths:
        folders, skipped = find_trials(p)
        for w in skipped:
            report(w)
        for folder in folders:
            trial = load_trial(folder, outcome=outcome)
            for w in trial.warnings:
                report(w)
            yield trial
