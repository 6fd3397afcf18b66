"""Peak memory of ``taqs inspect`` on hostile files, against the same command on the good log.

Builds, from a 6 s synthetic log, zstd and lz4 chunks of zeros (1 GiB and 3 GiB, declaring
their size or claiming 1 KiB, whole or cut), a chunk of 60 MiB of empty records within the
budget, and a ULog whose formats nest 255^4 uint64 values; runs ``taqs inspect`` (``taqs
import-ulog`` for the ULog) on each in a fresh process and reports its peak RSS (``wait4``)
next to the good log's. Issue 17's contract: a finding or exit 2, never exit 1, and peak memory
at most about 2x the decompressed size really read plus the outputs.

``python -m benchmarks hostile [--quick]`` (``--quick``: the 1 GiB bombs only).
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.hostile import bomb, ulog_nest_bomb
from benchmarks.table import Row, print_table


def _run(cmd: list[str]) -> tuple[int, float, float, str]:
    """(exit code, peak RSS in MiB, seconds, last stderr line) of a fresh process."""
    t = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        _, status, ru = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        lines = err.read().decode(errors="replace").strip().splitlines()
    return p.returncode, ru.ru_maxrss / 1024, time.perf_counter() - t, (lines[-1] if lines else "")


def main(argv: list[str]) -> None:
    from taqs import flightlog
    from taqs.flightlog._synthetic import synthetic_flight

    quick = "--quick" in argv
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as td:
        d = Path(td)
        good = d / "good.mcap"
        flightlog.write_flight(synthetic_flight(6.0, np.random.default_rng(7)), good,
                               encoding="ros2")
        cases: list[tuple[str, Path, list[str]]] = [("good log", good, [])]
        sizes = [1 << 30] if quick else [1 << 30, 3 << 30]
        for comp in ("zstd", "lz4"):
            for n in sizes:
                g = n >> 30
                cases.append((f"{comp} {g} GiB declared", bomb(good, d / f"{comp}{g}.mcap", n, comp),
                              []))
                cases.append((f"{comp} {g} GiB claims 1 KiB",
                              bomb(good, d / f"{comp}{g}k.mcap", n, comp, declared=1024), []))
            cases.append((f"{comp} 1 GiB cut, claims 1 KiB",
                          bomb(good, d / f"{comp}cut.mcap", 1 << 30, comp, declared=1024, cut=True),
                          []))
        cases.append(("zstd 60 MiB empty records", bomb(good, d / "flood.mcap", 60 << 20), []))
        ulog = ulog_nest_bomb(root / "data" / "real" / "ulog" /
                              "pyulog_sample_appended_multiple_fmuv4pro.ulg", d / "nest.ulg")
        rows: list[Row] = []
        base_rss = None
        print(f"{'case':34s} {'file':>10s} {'exit':>4s} {'peak MiB':>9s} {'s':>6s}  message")
        for name, path, _ in cases:
            rc, rss, secs, msg = _run(["taqs", "inspect", str(path)])
            if base_rss is None:
                base_rss = rss
            print(f"{name:34s} {path.stat().st_size:10d} {rc:4d} {rss:9.1f} {secs:6.1f}  "
                  f"{msg[:90]}")
            rows.append(Row(f"inspect: {name}", rss, "MiB", "good log", base_rss,
                            higher_is_better=False, target="exit 0/2, <= good + 2x read"))
        rc, rss, secs, msg = _run(["taqs", "import-ulog", str(ulog), "--out", str(d / "n.mcap")])
        print(f"{'ULog 255^4 nested uint64':34s} {ulog.stat().st_size:10d} {rc:4d} {rss:9.1f} "
              f"{secs:6.1f}  {msg[:90]}")
        rows.append(Row("import-ulog: 255^4 nested formats", rss, "MiB", "good log", base_rss,
                        higher_is_better=False, target="exit 2"))
        print_table("hostile inputs: peak RSS of a fresh taqs process", rows)


if __name__ == "__main__":
    import sys
    main(sys.argv[1:])
