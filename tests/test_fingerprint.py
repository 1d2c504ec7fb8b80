"""Behaviour unchanged: the fingerprint of tests/fingerprint.py against the one recorded for this
floating-point platform (see tests/fingerprint.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from fingerprint import fingerprint, platform_key, recorded


def test_behaviour_matches_the_recorded_fingerprint(tmp_path: Path) -> None:
    before = recorded()
    if before is None:
        pytest.skip(
            f"no fingerprint is recorded for this platform ({platform_key()}): record one from a known-good commit "
            "with `python tests/fingerprint.py --write`"
        )
    now = fingerprint(tmp_path)
    changed = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
    assert not changed, (
        f"behaviour changed in {', '.join(changed)}; if intended, record it anew with "
        "`python tests/fingerprint.py --write` and say so in the commit"
    )


def test_the_record_names_its_platforms() -> None:
    import json

    from fingerprint import RECORD

    platforms = json.loads(RECORD.read_text())["platforms"]
    assert platforms and all(isinstance(fp.get("plan_grasp"), list) and len(fp) >= 10 for fp in platforms.values())
