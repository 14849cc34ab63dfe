"""The journal of a study: every finished case appended at once to ``journal.jsonl`` in
the output folder, so a run that dies keeps what it finished and ``--resume`` goes on
from there.

Format: JSON Lines. The first line is the header, ``{"journal": 1, "study": ...,
"provenance": ...}`` (the study's definition, :meth:`compare.study.Study.to_dict`, and
who started it); every later line is one event, ``{"case": <case record>}`` or
``{"failed": {"key": ..., "reason": ...}}`` (a case the machinery lost: a worker that
died, never a solver status). A case's last event counts: a case that failed and then
finished on a resumed run is finished.

Each line is written whole and flushed to disk (``fsync``) before the run goes on. A
kill can still cut the last line short; a line counts only when it ends with a newline
and parses, so a cut line is never read as data, and a resumed run first cuts it off.
Any other line that does not parse means the file is not a journal of ours, and it is
refused (:class:`JournalError`), never read in part.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

from .io import json_default

JOURNAL = "journal.jsonl"
FORMAT = 1


class JournalError(ValueError):
    """A journal that cannot be used as asked: another study's, or not a journal."""


def _key(key) -> tuple:
    return (str(key[0]), int(key[1]))


def identity(study: dict) -> dict:
    """What makes two studies the same study: their definition without the command line
    (which names the scenario file as typed), as it reads back from JSON."""
    return json.loads(json.dumps({k: v for k, v in study.items() if k != "command"}, default=json_default))


@dataclasses.dataclass(frozen=True)
class JournalState:
    """What a journal holds: its ``header``, the finished ``cases`` and the ``failed``
    ones (keys ``("case", i)`` or ``("geometry", j)`` to records), and ``valid_bytes``,
    the length of its whole lines (a cut last line lies beyond)."""

    header: dict
    cases: dict
    failed: dict
    valid_bytes: int

    def differences(self, study: dict) -> list[str]:
        """The fields in which the journal's study differs from ``study`` (empty: the same)."""
        mine, other = identity(self.header.get("study", {})), identity(study)
        return sorted(k for k in set(mine) | set(other) if mine.get(k) != other.get(k))


def read_journal(path: Path) -> JournalState | None:
    """The journal at ``path``, or None when there is none (or not one whole line: a run
    killed while it wrote its header); :class:`JournalError` when the file is not a
    journal (its header, or a whole line that does not parse)."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return None
    end = data.rfind(b"\n") + 1   # whole lines only: a cut last line is not data
    lines = data[:end].splitlines()
    if not lines:
        return None   # not even its header was written whole: nothing was recorded
    try:
        events = [json.loads(line) for line in lines]
    except ValueError as exc:
        raise JournalError(f"{path} is not a journal of python -m compare.gap ({exc})") from None
    header = events[0]
    if not isinstance(header, dict) or header.get("journal") != FORMAT or "study" not in header:
        raise JournalError(f"{path} is not a journal of python -m compare.gap (no header of format {FORMAT})")
    cases: dict = {}
    failed: dict = {}
    for event in events[1:]:
        if "case" in event:
            key = _key(event["case"]["key"])
            cases[key] = event["case"]
            failed.pop(key, None)
        elif "failed" in event:
            key = _key(event["failed"]["key"])
            if key not in cases:
                failed[key] = event["failed"]
        else:
            raise JournalError(f"{path}: a line that is neither a case nor a failure: {str(event)[:80]}")
    return JournalState(header=header, cases=cases, failed=failed, valid_bytes=end)


class Journal:
    """An open journal, appending one whole line per event (see the module docstring)."""

    def __init__(self, path: Path, header: dict | None = None, state: JournalState | None = None):
        """Start a new journal at ``path`` with ``header``, or, with ``state`` (what
        :func:`read_journal` read there), go on appending to it after its whole lines."""
        self.path = Path(path)
        if state is None:
            self.header = {"journal": FORMAT, **(header or {})}
            self._fh = open(self.path, "w", encoding="utf-8")
            self._write(self.header)
        else:
            self.header = state.header
            self._fh = open(self.path, "r+", encoding="utf-8")
            self._fh.truncate(state.valid_bytes)   # a line cut by a kill goes
            self._fh.seek(state.valid_bytes)

    def _write(self, event: dict) -> None:
        self._fh.write(json.dumps(event, default=json_default, separators=(",", ":")) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def case(self, case: dict) -> None:
        """Record a finished case."""
        self._write({"case": case})

    def failure(self, failure: dict) -> None:
        """Record a case the machinery lost: ``{"key": ..., "reason": ...}``."""
        self._write({"failed": failure})

    def close(self) -> None:
        self._fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
