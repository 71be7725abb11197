"""Where the benchmarks put their figures: one JSON file each, in ``bench/results`` by default."""

from __future__ import annotations

import json
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def write_json(path: Path, document: dict) -> None:
    """``document`` as indented JSON at ``path``, its folder made if needed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=2) + "\n")
