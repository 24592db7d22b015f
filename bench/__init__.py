"""Benchmarks run by `safenav bench ...`; results are recorded in docs/BENCHMARKS.md."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def emit(result: dict[str, Any], path: Path | None) -> None:
    """A script benchmark's result: printed as JSON, and written to `path` if given."""
    text = json.dumps(result, indent=1)
    if path:
        path.write_text(text + "\n")
    print(text)
