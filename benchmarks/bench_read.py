"""Reading speed and peak memory of ``flightlog.read_flight`` against the mcap library.

Generates a 10-minute profile log at nominal rates (``flightlog.synthetic``; about 327,000
messages) in both encodings, then measures in the same run:

- ``read_flight`` (all topics into the Flight's arrays), messages per second;
- the mcap library's raw ``iter_messages`` (records only, no decoding) and its ROS 2
  ``iter_decoded_messages`` (the baselines);
- the JSON fixed-layout path against the generic one and against mcap + ``json.loads``;
- peak memory of ``read_flight`` in a fresh subprocess (RSS growth over the process after
  imports, and the tracemalloc peak), against the decompressed size of the topics read.

``python -m benchmarks read [--quick]`` (``--quick``: a 2-minute log).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.table import Row, print_table

_MEM_SCRIPT = r"""
import gc, json, os, resource, sys, tracemalloc
from taqs import flightlog
from taqs.flightlog._mcap_scan import scan_mcap
path, topics = sys.argv[1], json.loads(sys.argv[2])
flightlog.read_flight(path, topics=topics)          # warm up numba and imports
gc.collect()
def rss():
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
base = rss()
tracemalloc.start()
f = flightlog.read_flight(path, topics=topics)
cur, peak = tracemalloc.get_traced_memory()
tracemalloc.stop()
hwm = 0
with open("/proc/self/status") as fh:
    for line in fh:
        if line.startswith("VmHWM:"):
            hwm = int(line.split()[1]) * 1024
sc = scan_mcap(path, want=lambda ch, s: topics is None or ch.topic in topics)
decomp = sum(int(p.lengths.sum()) + 31 * len(p) for p in sc.payloads.values())
print(json.dumps({"peak_traced": peak, "rss_growth": max(0, hwm - base), "decomp": decomp}))
"""


def _best(fn, repeat: int) -> float:
    """Best CPU time (s) of ``repeat`` calls: CPU, not wall -- the machine is shared."""
    best = float("inf")
    for _ in range(repeat):
        t = time.process_time()
        fn()
        best = min(best, time.process_time() - t)
    return best


def _mcap_writer_time(src: Path, dst: Path) -> float:
    """Seconds the mcap library's Writer takes for the same messages (payloads pre-encoded)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        msgs = [(ch.id, m.log_time, m.data) for _, ch, m in reader.iter_messages()]
    t = time.process_time()
    with open(dst, "wb") as out:
        w = Writer(out)
        w.start()
        ids = {}
        for ch in summary.channels.values():
            sc = summary.schemas[ch.schema_id]
            sid = w.register_schema(sc.name, sc.encoding, sc.data)
            ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
        for cid, lt, data in msgs:
            w.add_message(ids[cid], log_time=lt, data=data, publish_time=lt)
        w.finish()
    return time.process_time() - t


def main(argv: list[str]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from taqs import flightlog
    from taqs.flightlog._synthetic import synthetic_flight

    quick = "--quick" in argv
    duration = 120.0 if quick else 600.0
    repeat = 2 if quick else 3
    flight = synthetic_flight(duration, np.random.default_rng(0))
    n_msgs = sum(len(df) for df in flight.topics.values())
    rows: list[Row] = []
    with tempfile.TemporaryDirectory() as tmp:
        paths = {}
        for enc in ("ros2", "json"):
            paths[enc] = Path(tmp) / f"ten_minutes_{enc}.mcap"
            flightlog.write_flight(flight, paths[enc], encoding=enc)  # warm-up (numba)
            t_w = _best(lambda: flightlog.write_flight(flight, paths[enc], encoding=enc), repeat)
            t_b = _mcap_writer_time(paths[enc], Path(tmp) / "baseline.mcap")
            rows.append(Row(f"write_flight {enc} (encode + write)", n_msgs / t_w, "msg/s",
                            "mcap Writer.add_message, payloads ready", n_msgs / t_b))
        flightlog.read_flight(paths["ros2"])  # compile / load the numba cache

        def raw() -> None:
            with open(paths["ros2"], "rb") as fh:
                for _ in make_reader(fh).iter_messages():
                    pass

        def decoded() -> None:
            with open(paths["ros2"], "rb") as fh:
                for _ in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                        .iter_decoded_messages():
                    pass

        t_raw = _best(raw, 1)
        t_dec = _best(decoded, 1)
        t_ros2 = _best(lambda: flightlog.read_flight(paths["ros2"]), repeat)
        t_json = _best(lambda: flightlog.read_flight(paths["json"]), repeat)
        def json_each() -> None:
            with open(paths["json"], "rb") as fh:
                for _, _, m in make_reader(fh).iter_messages():
                    json.loads(m.data)

        t_json_raw = _best(json_each, 2)
        from taqs.flightlog import _jsonfast as jsonfast

        jsonfast.FAST_PATH = False  # the generic path (pyarrow's JSON reader), same run
        try:
            t_json_generic = _best(lambda: flightlog.read_flight(paths["json"]), repeat)
        finally:
            jsonfast.FAST_PATH = True
        rate = n_msgs / t_ros2
        rows += [
            Row("read_flight ros2", rate, "msg/s", "mcap iter_messages (raw)", n_msgs / t_raw,
                target=">= 1e6 msg/s, ~10x raw"),
            Row("read_flight ros2", rate, "msg/s", "mcap_ros2 iter_decoded_messages",
                n_msgs / t_dec, target="~40x"),
            Row("read_flight json", n_msgs / t_json, "msg/s",
                "mcap iter_messages + json.loads each", n_msgs / t_json_raw,
                target=">= 0.6e6 msg/s and >= 10x"),
            Row("read_flight json (fixed-layout fast path)", n_msgs / t_json, "msg/s",
                "read_flight json, generic path (pyarrow reader)", n_msgs / t_json_generic),
            Row("read_flight json", n_msgs / t_json, "msg/s", "read_flight ros2 (cdr)",
                rate, target="cdr speed"),
        ]
        for enc, topics in (("ros2", None), ("ros2", ["/imu"]), ("json", None)):
            res = subprocess.run([sys.executable, "-c", _MEM_SCRIPT, str(paths[enc]),
                                  json.dumps(topics)], capture_output=True, text=True,
                                 check=True, env=dict(os.environ))
            m = json.loads(res.stdout.strip().splitlines()[-1])
            what = "all topics" if topics is None else ",".join(topics)
            rows.append(Row(f"peak RSS growth / decompressed, {enc} {what}",
                            m["rss_growth"] / m["decomp"], "x", target="<= 3x",
                            higher_is_better=False))
            rows.append(Row(f"peak traced alloc / decompressed, {enc} {what}",
                            m["peak_traced"] / m["decomp"], "x", target="<= 3x",
                            higher_is_better=False))
    print_table(f"read_flight: {duration / 60:.0f}-minute profile log, {n_msgs} messages "
                "(CPU time)", rows)


if __name__ == "__main__":
    main(sys.argv[1:])
