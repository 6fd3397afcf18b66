"""Every file of the MCAP conformance suite (data/real/mcap_conformance) scans and reads.

They are not profile logs: the check is that the generic MCAP layer finds exactly the records
the suite's JSON lists (messages with their bytes and times, metadata, channels) and that the
reader and ``taqs inspect`` handle them without error.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from taqs import flightlog
from taqs.flightlog._mcap_scan import scan_mcap
from taqs.cli._cmd_inspect import summarize

ROOT = Path(__file__).resolve().parent.parent / "data" / "real" / "mcap_conformance"
FILES = sorted(ROOT.glob("*/*.mcap"))


def _fields(rec: dict) -> dict:
    return dict(rec["fields"])


def test_suite_is_present() -> None:
    assert len(FILES) > 400


@pytest.mark.parametrize("name", sorted({p.parent.name for p in FILES}))
def test_conformance_family(name: str) -> None:
    for path in [p for p in FILES if p.parent.name == name]:
        expected = json.loads(path.with_suffix(".json").read_text())["records"]
        scan = scan_mcap(path)
        assert scan.truncated_at is None and not scan.corrupt_chunks, path.name
        msgs = [_fields(r) for r in expected if r["type"] == "Message"]
        chans = {int(_fields(r)["id"]): _fields(r) for r in expected if r["type"] == "Channel"}
        assert {c.id: c.topic for c in scan.channels.values()} == \
            {k: v["topic"] for k, v in chans.items()}, path.name
        got = []
        for cid, pay in scan.payloads.items():
            for i in range(len(pay)):
                got.append((cid, int(pay.log_time_ns[i]), pay.payload(i)))
        want = [(int(m["channel_id"]), int(m["log_time"]), bytes(int(b) for b in m["data"]))
                for m in msgs]
        assert sorted(got) == sorted(want), path.name
        meta = [_fields(r) for r in expected if r["type"] == "Metadata"]
        assert [(m["name"], m["metadata"]) for m in meta] == scan.metadata, path.name
        # the reader and inspect: readable, nothing decoded, the channel listed
        res = flightlog.read_log(path)
        assert res.flight.topics == {}
        doc = summarize(res)
        json.dumps(doc, allow_nan=False)
        assert set(doc["topics"]) == {v["topic"] for v in chans.values()}
        for topic, entry in doc["topics"].items():
            assert entry["count"] == sum(1 for m in msgs if chans[int(m["channel_id"])]["topic"]
                                         == topic)
