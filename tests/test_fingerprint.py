"""Behaviour unchanged: the fingerprint of tests/fingerprint.py against the one recorded."""

from __future__ import annotations

import json
from pathlib import Path

from fingerprint import RECORD, fingerprint


def test_behaviour_matches_the_recorded_fingerprint(tmp_path: Path) -> None:
    recorded = json.loads(RECORD.read_text())
    now = fingerprint(tmp_path)
    changed = sorted(k for k in set(recorded) | set(now) if recorded.get(k) != now.get(k))
    assert not changed, (
        f"behaviour changed in {', '.join(changed)}; if intended, record it anew with "
        "`python tests/fingerprint.py --write` and say so in the commit"
    )
