"""A labels file: which trial succeeded and which failed (and, optionally, how it failed).

``LABELS.csv`` has the header ``trial,outcome`` or ``trial,outcome,failure_class``; a row's
``trial`` is a path relative to the CSV's folder -- a HIRO trial folder, a bag, or a folder of
them (the row then labels every trial found under it) -- and ``#n`` after a bag's path selects
its n-th trial (``<bag>#<n>``, n from 1). ``outcome`` is ``success`` or ``failure`` (empty in a
template, not yet filled in); ``failure_class`` (any name, failures only) is the class the
failure-pattern model learns; ``note`` (optional, after ``failure_class``) is free text for
people (the trial recorder notes there how a trial ended), read by nothing. ``rcbht labels``
writes a template.
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

from rcbht_monitor.io.trials import OUTCOMES

HEADER = ("trial", "outcome", "failure_class")
NOTE = "note"  # the optional fourth column
HEADERS = (HEADER[:2], HEADER, (*HEADER, NOTE))


class LabelError(ValueError):
    """A labels file that cannot be used; the message names the file and the row."""


@dataclass(frozen=True)
class Label:
    """One row: ``path`` (resolved) and ``index`` (the ``#n`` of a bag trial, else None)."""

    row: int  # the line number in the file (the header is line 1)
    text: str  # the trial column as written
    path: Path
    index: int | None
    outcome: str | None  # None: left empty
    failure_class: str | None = None


@dataclass
class Labels:
    """The rows of a labels file, in file order."""

    file: Path
    rows: list[Label]

    @property
    def base(self) -> Path:
        """The folder the rows' paths are relative to."""
        return self.file.parent

    def where(self, label: Label) -> str:
        return f"{self.file} line {label.row} ({label.text})"


def split_index(text: str) -> tuple[str, int | None]:
    """``"bags/run1#3"`` -> ``("bags/run1", 3)``; a text without ``#<digits>`` -> (text, None)."""
    head, sep, tail = text.rpartition("#")
    if sep and tail.isdigit():
        return head, int(tail)
    return text, None


def read_labels(path: str | Path) -> Labels:
    """Read a labels file.

    Raises:
        FileNotFoundError: no file at ``path``.
        LabelError: a wrong header, a row of another length, an unknown outcome, a ``#0``, a
            failure class on a success, or a trial named by two rows (each names the line).
    """
    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"{file}: no such labels file (a CSV with the header "
                                f"{','.join(HEADER[:2])}[,failure_class]; rcbht labels writes one)")
    rows: list[Label] = []
    seen: dict[tuple[Path, int | None], Label] = {}
    with file.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = [h.strip().lower() for h in next(reader, [])]
        if tuple(header) not in HEADERS:
            raise LabelError(f"{file} line 1: the header is {','.join(HEADER[:2])}, "
                             f"{','.join(HEADER)} or {','.join(HEADERS[2])}, got "
                             f"{','.join(header) or 'nothing'}")
        for cells in reader:
            line = reader.line_num
            if not any(c.strip() for c in cells):
                continue
            if len(cells) > len(header) or not cells[0].strip():
                raise LabelError(f"{file} line {line}: expected {','.join(header)}, got "
                                 f"{','.join(cells)}")
            cells = [c.strip() for c in cells] + [""] * (len(header) - len(cells))
            text, outcome = cells[0], cells[1].lower()
            if outcome and outcome not in OUTCOMES:
                raise LabelError(f"{file} line {line} ({text}): outcome {cells[1]!r} is not "
                                 f"one of {', '.join(OUTCOMES)}")
            fclass = cells[2] if len(header) >= 3 and cells[2] else None
            if fclass and outcome != "failure":
                raise LabelError(f"{file} line {line} ({text}): a failure_class ({fclass!r}) "
                                 "is for failures only")
            rel, index = split_index(text)
            if index == 0:
                raise LabelError(f"{file} line {line} ({text}): trials of a bag count from #1")
            label = Label(line, text, _resolve(file.parent, rel), index, outcome or None,
                          fclass)
            key = (label.path, index)
            if key in seen:
                raise LabelError(f"{file} line {line} ({text}): a duplicate of line "
                                 f"{seen[key].row}")
            seen[key] = label
            rows.append(label)
    return Labels(file, rows)


def _resolve(base: Path, rel: str) -> Path:
    return (base / rel).resolve()


def relative(path: Path, base: Path) -> str:
    """``path`` relative to ``base`` (with ``..`` where needed), '/'-separated."""
    return Path(os.path.relpath(path.resolve(), base.resolve())).as_posix()


def write_labels(out: str | Path, rows: list[tuple[str, str | None, str | None]]) -> Path:
    """Write a labels file of ``(trial, outcome or None, failure_class or None)`` rows.

    Raises:
        FileExistsError: ``out`` exists (a filled-in file is never overwritten).
    """
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; give a new file name (a labels file is never "
                              "overwritten)")
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("x", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(HEADER)
        writer.writerows([(t, o or "", f or "") for t, o, f in rows])
    return out
