"""A task definition: the states a trial runs through, the sample period, the gradient
thresholds and the input topics of one robot, sensor and assembly -- one YAML file per task
(``config/tasks/hiro_snap.yaml`` is the default; docs/tasks.md describes every field).

:func:`load_task` reads and checks a file; every error names the file and the field.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

SCHEMA = "rcbht.task/1"
DEFAULT_TASK = "hiro_snap"
END_CHECKPOINT = "end"  # the checkpoint of the whole trial, after the task's states
MAX_NAME = 64  # characters of a state or task name
CONTACT_FORCE = 2.0  # N, the default first-contact threshold (HIRO's; ``contact_force``)


class TaskError(ValueError):
    """A task file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Task:
    """One task: its states (in order), the state messages that end a trial, the taxonomy's
    sample period, the threshold profiles (raw, :func:`~.config.load_config` builds them), the
    default topic names and the first-contact force (N) that labels the anytime model's
    training prefixes (training only: not part of :meth:`identity`)."""

    name: str
    states: tuple[str, ...]
    end_states: tuple[str, ...]
    sample_period: float
    profiles: dict[str, Any]
    default_profile: str
    topics: dict[str, str]
    idle_timeout: float
    description: str = ""
    contact_force: float = CONTACT_FORCE
    path: str = ""
    sha256: str = field(default="", compare=False)

    def __hash__(self) -> int:  # the profiles are dicts: hashed by what identifies the task
        return hash((self.sha256, self.path))

    @property
    def checkpoints(self) -> tuple[str, ...]:
        """The verdict points: the task's states, then ``end``."""
        return (*self.states, END_CHECKPOINT)

    def identity(self) -> dict[str, Any]:
        """What a model bundle records of the task (and what must match to use it)."""
        return {"name": self.name, "states": list(self.states),
                "end_states": list(self.end_states), "sample_period": self.sample_period,
                "profiles": self.profiles, "sha256": self.sha256}

    @property
    def tag(self) -> str:
        """``name@sha`` (12 hex digits): what the node messages carry to tell tasks apart."""
        return f"{self.name}@{self.sha256[:12]}"

    def differences(self, recorded: dict[str, Any]) -> list[str]:
        """The fields in which ``recorded`` (a bundle's :meth:`identity`) differs from this
        task, e.g. ``["states: ['a', 'b'] here, ['approach', ...] in the bundle"]``."""
        mine = self.identity()
        out = []
        for key in ("name", "states", "end_states", "sample_period", "profiles"):
            if key in recorded and _canonical(recorded[key]) != _canonical(mine[key]):
                out.append(f"{key}: {_short(mine[key])} here, {_short(recorded[key])} in the "
                           "bundle")
        return out


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=list)


def _short(value: Any, limit: int = 80) -> str:
    text = _canonical(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def task_from_identity(recorded: dict[str, Any]) -> Task:
    """The task a model bundle recorded (:meth:`Task.identity`), for its taxonomy.

    Raises:
        TaskError: the record is not a valid task.
    """
    raw = {k: recorded[k] for k in ("name", "states", "end_states", "sample_period", "profiles")
           if k in recorded}
    task = _task(raw, Path(f"<bundle task {recorded.get('name')!r}>"))
    if recorded.get("sha256") not in (None, task.sha256):
        raise TaskError(f"task {task.name!r} of the bundle: its SHA-256 does not match its fields")
    return task


def default_task_path() -> Path:
    """The shipped default task file (the source tree's, else the installed copy)."""
    source = Path(__file__).resolve().parents[2] / "config" / "tasks" / f"{DEFAULT_TASK}.yaml"
    if source.is_file():
        return source
    return Path(str(resources.files("rcbht_monitor._config") / "tasks" / f"{DEFAULT_TASK}.yaml"))


def load_task(path: str | Path | Task | None = None) -> Task:
    """Read a task file (None: the default task; a :class:`Task` is returned as is).

    Raises:
        FileNotFoundError: no file at ``path``.
        TaskError: a field is missing, of the wrong type or inconsistent (named).
    """
    if isinstance(path, Task):
        return path
    where = str(Path(path).resolve()) if path else str(default_task_path())
    return _load(where, _stamp(where))


def _stamp(path: str) -> tuple[int, int] | None:
    """When and how large the file is: a file written again is read again."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


@lru_cache(maxsize=16)
def _load(path: str, stamp: tuple[int, int] | None = None) -> Task:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such task file (a YAML file like "
                                f"config/tasks/{DEFAULT_TASK}.yaml)")
    text = p.read_text(encoding="utf-8")
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise TaskError(f"{p}: not valid YAML ({exc})") from None
    if not isinstance(raw, dict):
        raise TaskError(f"{p}: a task file is a YAML mapping (name:, states:, ...)")
    return _task(raw, p)


def _task(raw: dict[str, Any], p: Path) -> Task:
    def fail(key: str, why: str) -> TaskError:
        return TaskError(f"{p}: field '{key}': {why}")

    if raw.get("schema", SCHEMA) != SCHEMA:
        raise fail("schema", f"{raw['schema']!r}; this version reads {SCHEMA!r}")
    for key in ("name", "states", "sample_period", "profiles"):
        if key not in raw:
            raise fail(key, "missing")
    name = _name(raw["name"], "name", fail)
    states = raw["states"]
    if not isinstance(states, list) or not states:
        raise fail("states", "a list of at least one state name")
    states = tuple(_name(s, "states", fail) for s in states)
    ends = raw.get("end_states", ["end"])
    if not isinstance(ends, list) or not ends:
        raise fail("end_states", "a list of at least one state name")
    ends = tuple(_name(s, "end_states", fail) for s in ends)
    names = [*states, *ends]
    dup = sorted({s for s in names if names.count(s) > 1})
    if dup:
        raise fail("states", f"{dup} named twice (states and end_states are all distinct)")
    if "end" in states:
        raise fail("states", "'end' is the checkpoint of the whole trial, not a state name")
    period = raw["sample_period"]
    if isinstance(period, bool) or not isinstance(period, (int, float)) or \
            not (math.isfinite(period) and 1e-5 <= period <= 1.0):
        raise fail("sample_period", f"seconds between 1e-5 and 1, got {period!r}")
    profiles = raw["profiles"]
    if not isinstance(profiles, dict) or not profiles:
        raise fail("profiles", "a mapping of profile name -> {thresholds: {axis: [4 numbers]}}")
    for pname, prof in profiles.items():
        if not isinstance(prof, dict) or not isinstance(prof.get("thresholds"), dict):
            raise fail(f"profiles.{pname}", "needs thresholds: {axis: [pimp, bpos, mpos, spos]}")
    default = raw.get("default_profile", next(iter(profiles)))
    if default not in profiles:
        raise fail("default_profile", f"{default!r} is not one of {sorted(profiles)}")
    topics = {"wrench": "wrench", "state": "controller_state", **(raw.get("topics") or {})}
    if not all(isinstance(v, str) and v for v in topics.values()):
        raise fail("topics", f"topic names are non-empty strings, got {topics}")
    idle = raw.get("idle_timeout", 1.0)
    if isinstance(idle, bool) or not isinstance(idle, (int, float)) or not idle > 0:
        raise fail("idle_timeout", f"a positive number of seconds, got {idle!r}")
    contact = raw.get("contact_force", CONTACT_FORCE)
    if isinstance(contact, bool) or not isinstance(contact, (int, float)) or \
            not (math.isfinite(contact) and contact > 0):
        raise fail("contact_force", f"a positive number of newtons, got {contact!r}")
    ident = {"name": name, "states": list(states), "end_states": list(ends),
             "sample_period": float(period), "profiles": profiles}
    sha = hashlib.sha256(_canonical(ident).encode()).hexdigest()
    return Task(name, states, ends, float(period), profiles, str(default), topics, float(idle),
                str(raw.get("description", "")).strip(), float(contact), str(p), sha)


def _name(value: Any, key: str, fail) -> str:
    if not isinstance(value, str) or not value.strip():
        raise fail(key, f"names are non-empty strings, got {value!r}")
    value = value.strip()
    if len(value) > MAX_NAME or any(not c.isprintable() for c in value):
        raise fail(key, f"{value[:MAX_NAME]!r}...: at most {MAX_NAME} printable characters")
    return value
