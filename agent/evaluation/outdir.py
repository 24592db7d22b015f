"""Output folders for records: a record folder is replaced, anything else is left alone.

`safenav sim --out DIR` writes a record into DIR. A folder that holds a record (its
`record.json`, or only a record's files, as a flight cut short leaves) is cleared first, so
no file of an older flight (a cost map, a figure) can be
read as part of the new one; an empty or new folder is used as is; a non-empty folder that is
not a record is refused (it may be anything: a home directory, a repository) unless `force`,
and even then only the files a record consists of are removed.
"""

from __future__ import annotations

import shutil
from pathlib import Path

RECORD_FILES = (
    "record.json",
    "samples.f64",
    "events.jsonl",
    "plans.jsonl",
    "summary.json",
    "report.md",
    "trajectory.png",
    "robustness.png",
    "limits.png",
    "scenario.yaml",
)
RECORD_DIRS = ("costmaps", "px4")


class OutDirError(ValueError):
    """The output folder cannot be used (it names the folder and why)."""


def prepare_record_dir(out: Path, force: bool = False) -> Path:
    """Make `out` ready for a new record; raises OutDirError when it must not be touched."""
    if out.exists() and not out.is_dir():
        raise OutDirError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        ours = all(p.name in RECORD_FILES or p.name in RECORD_DIRS for p in out.iterdir())
        if not ((out / "record.json").is_file() or ours) and not force:
            raise OutDirError(
                f"--out {out}: the folder is not empty and holds no flight record "
                "(record.json); choose an empty or new folder, or pass --force to write "
                "into it (only a record's own files are replaced)"
            )
        for name in RECORD_FILES:
            (out / name).unlink(missing_ok=True)
        for name in RECORD_DIRS:
            if (out / name).is_dir():
                shutil.rmtree(out / name)
    out.mkdir(parents=True, exist_ok=True)
    return out
