"""Every finding code the ULog importer can emit is registered and documented."""

from __future__ import annotations

import re
from pathlib import Path

from taqs import flightlog

ROOT = Path(__file__).resolve().parent.parent


def test_ulog_codes_are_registered_and_documented() -> None:
    emitted: set[str] = set()
    for src in sorted((ROOT / "flightlog").glob("_ulog*.py")) + [ROOT / "flightlog" / "_px4_vehicle.py"]:
        emitted |= set(re.findall(r'"(ulog_[a-z_]+)"', src.read_text()))
    assert emitted, "the scan found no ulog_* codes: the importer's sources moved?"
    doc = (ROOT / "docs" / "ulog-import.md").read_text()
    assert sorted(emitted - set(flightlog.FINDING_CODES)) == []
    assert sorted(c for c in emitted if f"`{c}`" not in doc) == []
    for code in emitted:
        assert flightlog.FINDING_CODES[code] in ("info", "warning", "error")
