"""Checks on every message a node takes from the DDS domain, before any use: JSON parsed
with limits (size, nesting, number length), each schema's fields and types, name lengths;
the trial runs the segmenter announced; counts of what was rejected, per topic and reason.

Any process on the domain can publish on any topic, so nothing here trusts a message: a
message that fails raises :class:`InvalidMessageError` (its ``reason`` is what the counters and
``/diagnostics`` show). Limits are documented in docs/reliability.md.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from typing import Any

from rcbht_monitor.online.messages import PREFIX_SCHEMA, PRIMITIVE_SCHEMA, SUMMARY_SCHEMA

MAX_JSON_CHARS = 256 * 1024  # the largest message sent is a checkpoint, about 15 kB
MAX_DEPTH = 8                # a state summary nests 7 deep
MAX_NUMBER_CHARS = 40        # a float's repr has at most 24 characters
MAX_ITEMS = 100_000          # lists and objects of one message, all levels together
MAX_TRIAL_NAME = 128         # characters; a longer trial name is cut (flag trial-name-cut)
MAX_STATE_NAME = 64          # characters; a longer state message is rejected
MAX_TEXT = 1024              # any other string field (a flag, a reason)
MAX_LIST = 4096              # any list field (the pattern features have 601)


class InvalidMessageError(ValueError):
    """A message that fails a check; ``reason`` names the check (a short token)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def _number(kind: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(literal: str) -> Any:
        if len(literal) > MAX_NUMBER_CHARS:
            raise InvalidMessageError("number-too-long", f"{len(literal)} characters")
        return kind(literal)
    return parse


_INT, _FLOAT = _number(int), _number(float)


def parse_json(text: Any) -> dict[str, Any]:
    """The JSON object of a ``std_msgs/String`` payload, parsed with limits.

    Raises:
        InvalidMessageError: not a string, longer than :data:`MAX_JSON_CHARS`, not JSON, a number
            literal over :data:`MAX_NUMBER_CHARS`, nested over :data:`MAX_DEPTH`, more than
            :data:`MAX_ITEMS` containers and items, or not an object.
    """
    if not isinstance(text, str):
        raise InvalidMessageError("not-text", type(text).__name__)
    if len(text) > MAX_JSON_CHARS:
        raise InvalidMessageError("too-large", f"{len(text)} characters")
    try:
        data = json.loads(text, parse_int=_INT, parse_float=_FLOAT)
    except InvalidMessageError:
        raise
    except RecursionError:
        raise InvalidMessageError("too-deep") from None
    except ValueError as e:
        raise InvalidMessageError("not-json", str(e)[:80]) from None
    if not isinstance(data, dict):
        raise InvalidMessageError("not-object", type(data).__name__)
    _bounded(data)
    return data


def _bounded(data: Any) -> None:
    """Nesting depth and item count within the limits (iterative: no recursion)."""
    stack, items = [(data, 1)], 0
    while stack:
        node, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise InvalidMessageError("too-deep", f"over {MAX_DEPTH} levels")
        values = node.values() if isinstance(node, dict) else node
        items += len(values)
        if items > MAX_ITEMS:
            raise InvalidMessageError("too-many-items", f"over {MAX_ITEMS}")
        stack += [(v, depth + 1) for v in values if isinstance(v, (dict, list))]


# ----------------------------------------------------------------------------- field checks
Check = Callable[[Any, str], None]


def _fail(path: str, what: str) -> None:
    raise InvalidMessageError("bad-field", f"{path}: {what}")


def number(v: Any, path: str) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _fail(path, f"a number expected, got {type(v).__name__}")


def finite(v: Any, path: str) -> None:
    number(v, path)
    if not math.isfinite(v):
        _fail(path, "a finite number expected")


def count(v: Any, path: str) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 10**9:
        _fail(path, "an integer 0 .. 1e9 expected")


def boolean(v: Any, path: str) -> None:
    if not isinstance(v, bool):
        _fail(path, "true or false expected")


def text(limit: int = MAX_TEXT) -> Check:
    def check(v: Any, path: str) -> None:
        if not isinstance(v, str):
            _fail(path, f"a string expected, got {type(v).__name__}")
        if len(v) > limit:
            raise InvalidMessageError("name-too-long" if limit < MAX_TEXT else "bad-field",
                                 f"{path}: {len(v)} characters (at most {limit})")
    return check


def optional(check: Check) -> Check:
    def opt(v: Any, path: str) -> None:
        if v is not None:
            check(v, path)
    return opt


def list_of(check: Check, limit: int = MAX_LIST, size: int | None = None) -> Check:
    def each(v: Any, path: str) -> None:
        if not isinstance(v, list) or len(v) > limit or (size is not None and len(v) != size):
            _fail(path, f"a list of {size or f'at most {limit}'} expected")
        for k, x in enumerate(v):
            check(x, f"{path}[{k}]")
    return each


def dict_of(check: Check, limit: int = 16) -> Check:
    key = text(MAX_STATE_NAME)

    def each(v: Any, path: str) -> None:
        if not isinstance(v, dict) or len(v) > limit:
            _fail(path, f"an object of at most {limit} entries expected")
        for k, x in v.items():
            key(k, f"{path} key")
            check(x, f"{path}.{k}")
    return each


def fields(spec: dict[str, Check]) -> Check:
    """An object holding every field of ``spec`` (others are ignored), each checked."""
    def check(v: Any, path: str) -> None:
        if not isinstance(v, dict):
            _fail(path or "message", "an object expected")
        for name, field_check in spec.items():
            if name not in v:
                raise InvalidMessageError("missing-field", f"{path}{name}")
            field_check(v[name], f"{path}{name}")
    return check


TRIAL, STATE, RUN, TEXT = text(MAX_TRIAL_NAME), text(MAX_STATE_NAME), text(64), text()


def state_row(v: Any, path: str) -> None:
    """``[name, start]`` of a state."""
    if not isinstance(v, list) or len(v) != 2:
        _fail(path, "[name, start] expected")
    STATE(v[0], f"{path}[0]")
    finite(v[1], f"{path}[1]")


FLAGS = list_of(TEXT, 64)
WALL = optional(number)
SEGMENT = fields({k: finite for k in ("t_start", "t_end", "gradient", "avg", "max", "min")})
PAYLOAD = {"trial": TRIAL, "run": RUN, "profile": TEXT, "task": optional(TEXT),
           "states": list_of(state_row, 256),
           "n_samples": count, "t_first": finite, "t_last": finite,
           "thresholds": dict_of(list_of(finite, size=4)), "n_closed": dict_of(count),
           "open": dict_of(optional(SEGMENT)), "flags": FLAGS, "final": boolean}
KINDS: dict[str, Check] = {
    "trial_start": fields({"trial": TRIAL, "run": RUN, "profile": TEXT}),
    "primitive": fields({"trial": TRIAL, "run": RUN, "axis": STATE, "index": count,
                         "label": TEXT, "state": optional(STATE),
                         **{k: finite for k in ("t_start", "t_end", "gradient", "avg", "max",
                                                "min")}}),
    "checkpoint": fields({**PAYLOAD, "checkpoint": STATE, "pattern": optional(list_of(number)),
                          "state_wall": WALL, "state_sent": WALL, "wall": WALL}),
    "prefix": fields({**PAYLOAD, "t": finite, "eval_period": finite,
                      "contact": optional(finite), "wall": WALL}),
}
SUMMARY = fields({"trial": TRIAL, "run": RUN, "checkpoint": STATE, "complete": boolean,
                  "flags": FLAGS, "profile": optional(TEXT), "task": optional(TEXT),
                  "state_wall": WALL,
                  "walls": optional(list_of(number, size=5)),
                  "summary": fields({"axes": list_of(STATE, 16), "last_state": optional(STATE),
                                     "windows": dict_of(fields({}), 64),
                                     "pattern": optional(list_of(number))})})
PREFIX = fields({"trial": TRIAL, "run": RUN, "t": finite, "state": optional(STATE),
                 "complete": boolean, "flags": FLAGS, "profile": optional(TEXT),
                 "task": optional(TEXT), "t_first": optional(finite), "wall": WALL,
                 "contact": optional(finite),
                 "walls": optional(list_of(number, size=5)),
                 "eval_period": optional(number), "features": list_of(number)})


def _schema(data: dict[str, Any], schema: str) -> None:
    if data.get("schema") != schema:
        raise InvalidMessageError("schema", f"{str(data.get('schema'))[:40]!r}, expected {schema}")


def _message(text_: Any, schema: str, check: Check) -> dict[str, Any]:
    """A message of ``schema``: parsed, its schema and its fields checked."""
    data = parse_json(text_)
    _schema(data, schema)
    check(data, "")
    return data


def segmenter_message(text_: Any) -> dict[str, Any]:
    """A ``rcbht/primitives`` (or ``rcbht/runs``) message, checked.

    Args:
        text_: the ``std_msgs/String`` payload.

    Returns:
        The message: schema ``rcbht.primitive/3``, a known kind, its fields.

    Raises:
        InvalidMessageError: it fails a check (``reason`` names which).
    """
    data = parse_json(text_)
    _schema(data, PRIMITIVE_SCHEMA)
    check = KINDS.get(data.get("kind"))  # type: ignore[arg-type]
    if check is None:
        raise InvalidMessageError("unknown-kind", str(data.get("kind"))[:40])
    check(data, "")
    return data


def run_announcement(text_: Any) -> dict[str, Any]:
    """A ``rcbht/runs`` message, checked: a segmenter ``trial_start``.

    Raises:
        InvalidMessageError: it fails a check, or is another kind (``not-trial-start``).
    """
    data = segmenter_message(text_)
    if data["kind"] != "trial_start":
        raise InvalidMessageError("not-trial-start", str(data["kind"])[:40])
    return data


def summary_message(text_: Any) -> dict[str, Any]:
    """A ``rcbht/state_summary`` message, checked.

    Raises:
        InvalidMessageError: it fails a check (``reason`` names which).
    """
    return _message(text_, SUMMARY_SCHEMA, SUMMARY)


def prefix_message(text_: Any) -> dict[str, Any]:
    """A ``rcbht/prefix`` message, checked (as :func:`summary_message`)."""
    return _message(text_, PREFIX_SCHEMA, PREFIX)


def state_name(text_: Any) -> str:
    """A ``controller_state`` payload, stripped.

    Raises:
        InvalidMessageError: not a string, or longer than :data:`MAX_STATE_NAME`
            characters once stripped (``name-too-long``).
    """
    name = text_.strip() if isinstance(text_, str) else text_
    STATE(name, "state")
    return name


def trial_name(text_: str) -> tuple[str, bool]:
    """A ``rcbht/trial`` payload.

    Returns:
        ``(name, cut)``: the name stripped and cut to :data:`MAX_TRIAL_NAME` characters,
        and whether it was cut.
    """
    name = text_.strip()
    return name[:MAX_TRIAL_NAME], len(name) > MAX_TRIAL_NAME


# ----------------------------------------------------------------------- announced runs
class Runs:
    """The trial runs the segmenter announced on ``rcbht/runs`` (the last :attr:`KEEP`),
    in order: per segmenter instance (``run`` is ``<instance>-<n>-<token>``) a run's ``n``
    must exceed the last one's, so an old announcement replayed is refused."""

    KEEP = 8

    def __init__(self) -> None:
        self.trials: dict[str, str] = {}  # run -> trial, oldest first
        self.order: dict[str, int] = {}  # run -> its place among the announcements
        self.last_n: dict[str, int] = {}  # segmenter instance -> the last run's n
        self.announced = 0

    def announce(self, msg: dict[str, Any]) -> bool:
        """Learn a run from its ``trial_start``.

        Returns:
            False when it was known already.

        Raises:
            InvalidMessageError: a run not after its segmenter's last (``replayed-run``),
                or a malformed run id (``bad-run``).
        """
        run = msg["run"]
        if run in self.trials:  # the latched copy again, or the run renamed before a sample
            self.trials[run] = msg["trial"]
            return False
        instance, n = run_order(run)
        if n <= self.last_n.get(instance, 0):
            raise InvalidMessageError("replayed-run", f"{run} after run {self.last_n[instance]}")
        self.last_n[instance] = n
        self.trials[run] = msg["trial"]
        self.announced += 1
        self.order[run] = self.announced
        while len(self.trials) > self.KEEP:
            old = next(iter(self.trials))
            del self.trials[old]
            self.order.pop(old, None)
        return True

    def index(self, run: str | None) -> int:
        """The run's place among the announcements (0: not among the last few)."""
        return self.order.get(run, 0)  # type: ignore[arg-type]

    def known(self, msg: dict[str, Any]) -> bool:
        """The message's run was announced, for the trial it names.

        Raises:
            InvalidMessageError: the run is another trial's (``run-mismatch``).
        """
        trial = self.trials.get(msg.get("run"))  # type: ignore[arg-type]
        if trial is not None and trial != msg.get("trial"):
            raise InvalidMessageError("run-mismatch", f"run {msg.get('run')} is trial {trial!r}")
        return trial is not None


def run_order(run: str) -> tuple[str, int]:
    """``(instance, n)`` of a run id ``<instance>-<n>-<token>``.

    Raises:
        InvalidMessageError: the id is not of that form (``bad-run``).
    """
    parts = run.split("-")
    if len(parts) != 3 or not parts[1].isdigit():
        raise InvalidMessageError("bad-run", run[:64])
    return parts[0], int(parts[1])


# ----------------------------------------------------------------------- rejection counts
class InputStats:
    """Counts of the messages a node rejected (per topic and reason) and of exceptions its
    callbacks raised; says when to log (the first of each kind, then at most every
    ``log_every`` s) and the ``rcbht: inputs`` status (WARN while rejections come, until
    ``quiet`` s without one)."""

    def __init__(self, log_every: float = 5.0, quiet: float = 5.0) -> None:
        self.counts: dict[tuple[str, str], int] = {}
        self.log_every, self.quiet = log_every, quiet
        self._logged: dict[tuple[str, str], float] = {}
        self.last: float | None = None  # monotonic time of the last rejection
        self.reported_ok = True
        self.notes: dict[str, str] = {}  # reported once: e.g. a trial storm

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def count(self, topic: str, reason: str) -> bool:
        """Count one rejection; True when it should be logged now."""
        key = (topic, reason)
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        self.last, self.reported_ok = now, False
        if now - self._logged.get(key, -math.inf) >= self.log_every:
            self._logged[key] = now
            return True
        return False

    def note(self, key: str, message: str) -> bool:
        """Record a condition to report (True when it is new: to be logged once)."""
        if self.notes.get(key) == message:
            return False
        self.notes[key] = message
        self.last, self.reported_ok = time.monotonic(), False
        return True

    def status(self) -> tuple[bool, dict[str, str]] | None:
        """``(warn, values)`` of the ``rcbht: inputs`` status due now, or None (nothing
        rejected, or the all-clear already reported)."""
        if self.last is None or self.reported_ok:
            return None
        warn = time.monotonic() - self.last < self.quiet
        if not warn:
            self.reported_ok = True  # one OK after the rejections stopped, then silence
        values = {f"{topic} {reason}": str(n) for (topic, reason), n in self.counts.items()}
        return warn, {**values, **self.notes}
