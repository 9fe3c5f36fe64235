"""Where the team's real recordings are: $HEADRIG_SHARED_DATA, else the first ``shared/data`` beside the
repository or one of its parents (a checkout in a worktree folder sits deeper than ../shared)."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def find_shared_data() -> Path:
    if os.environ.get("HEADRIG_SHARED_DATA"):
        return Path(os.environ["HEADRIG_SHARED_DATA"])
    for parent in REPO.parents:
        candidate = parent / "shared" / "data"
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared" / "data"


SHARED_DATA = find_shared_data()
