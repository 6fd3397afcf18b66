"""The batch engine on its own, with a small stage list injected (fast, no numerics).

The stages here read tiny JSON "logs" (a vehicle, a t0 and parameter values); they exercise
everything the engine owns: discovery, hashing and the up-to-date rule, per-log failure
records, atomic landing and its recovery, the three backends giving one table, worker death,
the fleet table, the jump test and the report. The real stages are tested on sample flights in
``test_fleet_batch.py``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from taqs.fleet import (
    BatchSettings, Check, Parameter, Stage, StageContext, build_fleet_report, build_fleet_table,
    find_logs, parameter_drifts, parameter_jumps, run_batch, stage_timings,
)
from taqs.fleet._results import batch_lock, land, logs_dir, recover, result_name
from taqs.fleet import LogOutcome
from taqs.fleet._trends import band_failures, jump_z
from taqs.errors import ConfigError, LogUnusableError, NotIdentifiableError

# --- a fake pipeline: module-level functions so they pickle to worker processes -------------

def _read(ctx: StageContext) -> None:
    try:
        doc = json.loads(ctx.log_path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise LogUnusableError("not a test log", path=str(ctx.log_path)) from None
    ctx.artifacts["doc"] = doc
    if "vehicle_id" in doc:
        ctx.row["vehicle"] = doc["vehicle_id"]
    ctx.row["t0_ns"] = int(doc["t0_ns"])
    ctx.row["case"] = doc.get("case", "hover")
    ctx.output("findings.json").write_text("[]", encoding="utf-8")


def _fit(ctx: StageContext) -> None:
    doc = ctx.artifacts["doc"]
    if doc.get("flat"):
        raise NotIdentifiableError("no excitation in any segment")
    if doc.get("crash"):
        os._exit(17)  # a worker that dies (segfault, OOM killer)
    if doc.get("bug"):
        raise ZeroDivisionError("float division by zero")
    if doc.get("interrupt_while") and Path(doc["interrupt_while"]).exists():
        raise KeyboardInterrupt  # Ctrl-C in the middle of the batch
    if doc.get("hang"):
        try:
            time.sleep(60.0)  # a log that never finishes
        except Exception:  # noqa: BLE001, S110 - swallows every error, yet not the timeout
            pass
    for name, (v, s) in doc["params"].items():
        ctx.parameters[name] = Parameter(v, s, "rad/s^2/N")
    ctx.row["vaf_phi"] = float(doc.get("vaf", 0.95))
    ctx.output("PARAMS.json").write_text(json.dumps(doc["params"]), encoding="utf-8")


def _claims(ctx: StageContext) -> None:
    err = float(ctx.artifacts["doc"].get("roll_err_deg", 0.3))
    ctx.checks.append(Check("hover_roll_p95_deg", err, 0.6, "deg", err <= 0.6, "+/-0.6 deg"))
    ctx.output("summary.json").write_text(json.dumps({"roll": err}), encoding="utf-8")


FAKE = (Stage("read", _read, ("findings.json",)),
        Stage("fit", _fit, ("PARAMS.json",), required=False),
        Stage("claims", _claims, ("summary.json",)))


def _log(path: Path, **doc: object) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


@pytest.fixture()
def fleet_dir(tmp_path: Path) -> Path:
    d = tmp_path / "flights"
    day = 86_400 * 10**9
    for i in range(4):
        _log(d / "vehicle_a" / f"a{i}.mcap", vehicle_id="A7", t0_ns=1_700_000_000 * 10**9 + i * day,
             params={"b_phi": [10.0 + 0.01 * i, 0.1], "b_psi": [1.0, 0.02]})
    # b_phi of vehicle B jumps by 1.0 with standard errors 0.1: z = 1/sqrt(0.02) = 7.1
    _log(d / "vehicle_b" / "b0.mcap", t0_ns=1_700_000_000 * 10**9,
         params={"b_phi": [10.0, 0.1], "b_psi": [1.0, 0.02]})
    _log(d / "vehicle_b" / "b1.mcap", t0_ns=1_700_000_000 * 10**9 + day, roll_err_deg=0.9,
         params={"b_phi": [11.0, 0.1], "b_psi": [1.0, 0.02]})
    (d / "vehicle_b" / "broken.mcap").write_bytes(b"\x89MCAP0\r\n\xff\xfe truncated")
    _log(d / "vehicle_b" / "flat.mcap", t0_ns=1_700_000_000 * 10**9 + 2 * day, flat=True,
         params={})
    (d / "vehicle_b" / "notes.txt").write_text("not a log", encoding="utf-8")
    return d


def _mtimes(results: Path) -> dict[str, int]:
    return {str(p.relative_to(results)): p.stat().st_mtime_ns
            for p in logs_dir(results).rglob("*") if p.is_file()}


def test_batch_records_failures_and_goes_on(fleet_dir: Path, tmp_path: Path) -> None:
    res = run_batch([fleet_dir], tmp_path / "out", stages=FAKE, jobs=1)
    assert len(res.logs) == 8  # notes.txt is not a log
    by_log = {Path(s.log).name: s for s in res.logs}
    assert by_log["broken.mcap"].error == {
        "stage": "read", "exit_code": 2, "kind": "LogUnusableError",
        "message": f"{fleet_dir / 'vehicle_b' / 'broken.mcap'}: not a test log"}
    # an optional stage's failure: the log is partial, later stages still ran
    assert by_log["flat.mcap"].error["exit_code"] == 6
    assert by_log["flat.mcap"].error["stage"] == "fit"
    assert by_log["flat.mcap"].status == "partial" and by_log["broken.mcap"].status == "failed"
    assert len(res.failed) == 2 and len(res.ran) == 8
    t = res.table.set_index("log")
    assert t.loc["broken.mcap", "status"] == "failed"
    assert t.loc["a2.mcap", "vehicle"] == "A7" and t.loc["a2.mcap", "vehicle_source"] == "metadata"
    assert t.loc["b1.mcap", "vehicle"] == "vehicle_b"  # fallback: the log's folder name
    assert t.loc["b1.mcap", "vehicle_source"] == "folder"
    assert t.loc["a1.mcap", "date"] == "2023-11-15"  # 1.7e9 s + 1 day, UTC
    assert t.loc["b1.mcap", "b_phi"] == 11.0 and t.loc["b1.mcap", "b_phi_std"] == 0.1
    assert not t.loc["b1.mcap", "passed"] and t.loc["b0.mcap", "passed"]
    assert pd.isna(t.loc["broken.mcap", "passed"])
    assert t.loc["flat.mcap", "status"] == "partial" and t.loc["flat.mcap", "passed"]
    # the failed log keeps what its stages wrote before the failure, and its traceback
    flat = logs_dir(tmp_path / "out") / by_log["flat.mcap"].result
    assert (flat / "findings.json").is_file() and (flat / "traceback.txt").is_file()
    assert not (flat / "PARAMS.json").exists() and (flat / "summary.json").is_file()
    broken = logs_dir(tmp_path / "out") / by_log["broken.mcap"].result
    assert sorted(p.name for p in broken.iterdir()) == ["result.json", "traceback.txt"]
    # the table on disk is the table returned
    disk = pd.read_parquet(tmp_path / "out" / "fleet.parquet")
    pd.testing.assert_frame_equal(disk, res.table, check_dtype=False)
    import pyarrow.parquet as papq

    meta = json.loads(papq.read_schema(tmp_path / "out" / "fleet.parquet").metadata[b"taqs.fleet"])
    assert meta["units"]["b_phi"] == "rad/s^2/N"
    assert meta["checks"]["hover_roll_p95_deg"]["bound"] == 0.6
    csv = pd.read_csv(tmp_path / "out" / "fleet.csv")
    assert list(csv.columns) == list(res.table.columns) and len(csv) == 8


def test_rerun_does_no_work_and_changes_rerun_only_what_changed(fleet_dir: Path,
                                                                tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_batch([fleet_dir], out, stages=FAKE, jobs=1)
    before = _mtimes(out)
    outputs = {p.name: p.stat().st_mtime_ns for p in out.glob("fleet.*")}
    again = run_batch([fleet_dir], out, stages=FAKE, jobs=1)
    assert len(again.up_to_date) == 8 and not again.ran
    assert _mtimes(out) == before  # not one result file rewritten
    # nor the fleet table and report: they were made from the same table
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("fleet.*")} == outputs
    assert {"fleet.parquet", "fleet.csv", "fleet.html"} <= set(outputs)
    assert len(again.failed) == 2  # a recorded failure is still reported
    # one log's content changes: only that log runs again
    _log(fleet_dir / "vehicle_a" / "a0.mcap", vehicle_id="A7", t0_ns=1_700_000_000 * 10**9,
         params={"b_phi": [10.5, 0.1], "b_psi": [1.0, 0.02]})
    third = run_batch([fleet_dir], out, stages=FAKE, jobs=1)
    assert [Path(s.log).name for s in third.ran] == ["a0.mcap"]
    assert third.table.set_index("log").loc["a0.mcap", "b_phi"] == 10.5
    # settings that change results rerun everything; the report's threshold only the report
    html_before = (out / "fleet.html").stat().st_mtime_ns
    assert not run_batch([fleet_dir], out, stages=FAKE, jobs=1,
                         settings=BatchSettings(jump_sigma=3.0)).ran
    assert (out / "fleet.html").stat().st_mtime_ns != html_before
    assert "|p2 - p1| &gt; 3 sqrt" in (out / "fleet.html").read_text(encoding="utf-8")
    assert len(run_batch([fleet_dir], out, stages=FAKE, jobs=1,
                         settings=BatchSettings(smooth=False)).ran) == 8
    # retry_failed runs exactly the failed ones
    retry = run_batch([fleet_dir], out, stages=FAKE, jobs=1, retry_failed=True,
                      settings=BatchSettings(smooth=False))
    assert sorted(Path(s.log).name for s in retry.ran) == ["broken.mcap", "flat.mcap"]


def _comparable(t: pd.DataFrame) -> pd.DataFrame:
    return t.reset_index(drop=True)


def test_processes_and_dask_give_the_same_table(fleet_dir: Path, tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    serial = run_batch([fleet_dir], tmp_path / "serial", stages=FAKE, jobs=1)
    procs = run_batch([fleet_dir], tmp_path / "procs", stages=FAKE, jobs=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        dask = run_batch([fleet_dir], tmp_path / "dask", stages=FAKE, dask=client)
        assert len(dask.ran) == 8
        assert not run_batch([fleet_dir], tmp_path / "dask", stages=FAKE, dask=client).ran
        # a scheduler address, as `--dask tcp://host:8786` gives it
        by_address = run_batch([fleet_dir], tmp_path / "addr", stages=FAKE,
                               dask=cluster.scheduler_address)
        assert by_address.backend == f"dask {cluster.scheduler_address}"
    pd.testing.assert_frame_equal(_comparable(serial.table), _comparable(by_address.table))
    pd.testing.assert_frame_equal(_comparable(serial.table), _comparable(procs.table))
    pd.testing.assert_frame_equal(_comparable(serial.table), _comparable(dask.table))
    # byte-identical CSV: the table holds no timings or host names
    assert ((tmp_path / "serial" / "fleet.csv").read_bytes()
            == (tmp_path / "dask" / "fleet.csv").read_bytes())
    timings = stage_timings(tmp_path / "procs")
    assert set(timings["stage"]) == {"read", "fit", "claims"}
    assert (timings["seconds"] >= 0).all()


def test_a_worker_that_dies_fails_its_log_only(fleet_dir: Path, tmp_path: Path) -> None:
    _log(fleet_dir / "vehicle_b" / "crash.mcap", t0_ns=0, crash=True, params={})
    res = run_batch([fleet_dir], tmp_path / "out", stages=FAKE, jobs=2)
    by_log = {Path(s.log).name: s for s in res.logs}
    assert by_log["crash.mcap"].error["stage"] == "worker"
    assert "died" in by_log["crash.mcap"].error["message"]
    assert len(res.failed) == 3  # crash, broken, flat: every other log has its results
    assert all(by_log[f"a{i}.mcap"].error is None for i in range(4))


def test_a_bug_in_a_stage_is_exit_class_1_with_one_line(fleet_dir: Path, tmp_path: Path) -> None:
    _log(fleet_dir / "bug.mcap", t0_ns=0, bug=True, params={})
    res = run_batch([fleet_dir / "bug.mcap"], tmp_path / "out", stages=FAKE, jobs=1)
    err = res.logs[0].error
    assert err["exit_code"] == 1 and err["kind"] == "ZeroDivisionError"
    assert err["message"] == "internal error (ZeroDivisionError: float division by zero)"


def test_interrupted_landing_is_repaired(tmp_path: Path) -> None:
    out = tmp_path / "out"
    base = logs_dir(out)
    # a complete new version whose rename never happened, its old version renamed aside
    land(LogOutcome("x-1", {"schema": "taqs.fleet.result/1", "status": "ok"}, {"a": b"1"}), out)
    os.rename(base / "x-1", base / ".old-0123456789ab-x-1")
    (base / ".tmp-ba9876543210-x-1").mkdir()
    (base / ".tmp-ba9876543210-x-1" / "a").write_bytes(b"2")
    (base / ".tmp-ba9876543210-x-1" / "result.json").write_text(
        '{"schema": "taqs.fleet.result/1", "status": "ok"}')
    # a partial folder (no manifest) of another log, and an old version with no new one
    (base / ".tmp-aaaaaaaaaaaa-y-2").mkdir()
    land(LogOutcome("z-3", {"schema": "taqs.fleet.result/1", "status": "ok"}, {"a": b"3"}), out)
    os.rename(base / "z-3", base / ".old-bbbbbbbbbbbb-z-3")
    recover(out)
    assert sorted(p.name for p in base.iterdir()) == ["x-1", "z-3"]
    assert (base / "x-1" / "a").read_bytes() == b"2"  # the complete new version wins
    assert (base / "z-3" / "a").read_bytes() == b"3"  # the old one is restored


def test_two_batches_cannot_share_a_results_folder(tmp_path: Path) -> None:
    with batch_lock(tmp_path), pytest.raises(ConfigError, match="another batch"):
        with batch_lock(tmp_path):
            pass
    with batch_lock(tmp_path):  # released when the first one ends
        pass


def test_discovery(fleet_dir: Path, tmp_path: Path) -> None:
    out = fleet_dir / "results"
    (out / "logs" / "x").mkdir(parents=True)
    (out / "logs" / "x" / "flight.mcap").write_bytes(b"")  # an output, never an input
    (fleet_dir / "vehicle_c").mkdir()
    (fleet_dir / "vehicle_c" / "C.ULG").write_bytes(b"")
    logs = find_logs([fleet_dir, str(fleet_dir / "vehicle_a" / "*.mcap")], exclude=out)
    names = [lg.path.name for lg in logs]
    assert names.count("a0.mcap") == 1  # named twice, found once
    assert "flight.mcap" not in names and "notes.txt" not in names
    assert {lg.format for lg in logs if lg.path.name == "C.ULG"} == {"ulog"}
    assert len(logs) == 9  # 8 fixture logs and C.ULG
    with pytest.raises(ConfigError, match="matches no file"):
        find_logs([str(tmp_path / "*.nothing")])
    with pytest.raises(ConfigError, match="no such file"):
        find_logs([tmp_path / "missing"])
    with pytest.raises(ConfigError, match="not a log"):
        find_logs([fleet_dir / "vehicle_b" / "notes.txt"])
    # result folder names are stable and distinct for same-named logs in different folders
    assert result_name(fleet_dir / "vehicle_a" / "a0.mcap") != result_name(fleet_dir / "a0.mcap")
    assert result_name(fleet_dir / "vehicle_a" / "a0.mcap").startswith("a0-")


def test_jump_test_and_band_failures(fleet_dir: Path, tmp_path: Path) -> None:
    res = run_batch([fleet_dir], tmp_path / "out", stages=FAKE, jobs=1)
    jumps = parameter_jumps(res.table, k=2.0)
    # vehicle A drifts 0.01 per flight with s = 0.1 (z = 0.07): no jump; B jumps by 1.0
    assert [(j.vehicle, j.parameter, j.log_before, j.log_after) for j in jumps] == [
        ("vehicle_b", "b_phi", "b0.mcap", "b1.mcap")]
    assert jumps[0].z == pytest.approx(1.0 / np.sqrt(0.02), rel=1e-12)  # exact arithmetic
    assert jump_z(1.0, 0.0, 2.0, 0.1) != jump_z(1.0, 0.0, 2.0, 0.1)  # NaN: s <= 0 not tested
    assert not parameter_jumps(res.table, k=8.0)
    fails = band_failures(res.table)
    assert [(f.log, f.check, f.measured, f.bound) for f in fails] == [
        ("b1.mcap", "hover_roll_p95_deg", 0.9, 0.6)]


def test_fleet_report_is_self_contained(fleet_dir: Path, tmp_path: Path) -> None:
    res = run_batch([fleet_dir], tmp_path / "out", stages=FAKE, jobs=1)
    page = (tmp_path / "out" / "fleet.html").read_text(encoding="utf-8")
    # the batch's own table (with its prediction columns) and predictions make the same page
    assert page == build_fleet_report(res.table, predictions=res.predictions)
    assert page.count('src="data:image/svg+xml;base64,') == 2  # one trend figure per vehicle
    for ref in ("http://", "https://", "<script src", "<link"):
        assert ref not in page
    assert "b1.mcap" in page and "not a test log" in page
    assert "|p2 - p1| &gt; 2 sqrt(s1^2 + s2^2)" in page
    assert res.report_path == tmp_path / "out" / "fleet.html"


def test_empty_results_and_bad_arguments(tmp_path: Path) -> None:
    assert build_fleet_table(tmp_path).empty
    build_fleet_report(build_fleet_table(tmp_path))  # renders with nothing in it
    with pytest.raises(ConfigError):
        run_batch([tmp_path], tmp_path / "out", stages=FAKE, jobs=0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no .mcap or .ulg log in"):
        run_batch([tmp_path / "empty"], tmp_path / "out", stages=FAKE)
    with pytest.raises(ConfigError):
        BatchSettings(jump_sigma=0.0)
    with pytest.raises(ConfigError):
        Stage("bad name!", _read)
    with pytest.raises(ConfigError):
        Stage("read", _read, ("../escape.json",))


def test_drift_test_finds_a_slow_trend_the_jump_test_misses() -> None:
    day = 86_400
    t0 = [pd.Timestamp(1_700_000_000 + i * day, unit="s", tz="UTC").isoformat() for i in range(6)]
    rows = [{"log": f"a{i}", "vehicle": "A", "status": "ok", "t0_utc": t0[i],
             "b_phi": 10.0 + 0.05 * i, "b_phi_std": 0.1, "b_psi": 1.0, "b_psi_std": 0.02}
            for i in range(6)]
    table = pd.DataFrame(rows)
    table.attrs["parameters"] = ["b_phi", "b_psi"]
    assert not parameter_jumps(table)  # each step is 0.05 against s = 0.1
    (d,) = parameter_drifts(table)
    # exact straight line: slope 0.05/day; se = 1/sqrt(sum w (x - xm)^2) = 1/sqrt(100 * 17.5)
    assert d.parameter == "b_phi" and d.slope_per_day == pytest.approx(0.05, rel=1e-9)
    assert d.se_per_day == pytest.approx(1.0 / np.sqrt(1750.0), rel=1e-9)
    assert d.change == pytest.approx(0.25, rel=1e-9) and d.n == 6
    # scatter beyond the standard errors widens se (Birge ratio) and removes the flag
    noisy = table.copy()
    noisy["b_phi"] = noisy["b_phi"] + np.array([0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    assert not parameter_drifts(noisy)


def test_dask_workers_of_another_version_are_refused() -> None:
    from taqs.fleet._executors import _check_workers

    class FakeClient:  # the one method _check_workers uses, with the answers a cluster gives
        def __init__(self, versions: dict[str, str] | Exception) -> None:
            self.versions = versions

        def run(self, fn):
            if isinstance(self.versions, Exception):
                raise self.versions
            return self.versions

    from taqs import __version__

    _check_workers(FakeClient({"tcp://a:1": __version__}))
    _check_workers(FakeClient({}))  # adaptive, scaled to zero: workers come with the tasks
    with pytest.raises(ConfigError, match=r"tcp://b:2 runs taqs 0\.0\.0"):
        _check_workers(FakeClient({"tcp://a:1": __version__, "tcp://b:2": "0.0.0"}))
    with pytest.raises(ConfigError, match="cannot run the toolkit"):
        _check_workers(FakeClient(ModuleNotFoundError("No module named 'taqs'")))


def test_a_stopped_batch_resumes_without_losing_work(fleet_dir: Path, tmp_path: Path) -> None:
    marker = tmp_path / "ctrl-c"
    marker.write_text("")
    # b0 sorts after a0..a3: the batch is stopped at b0, after four logs landed
    _log(fleet_dir / "vehicle_b" / "b0.mcap", t0_ns=1_700_000_000 * 10**9,
         params={"b_phi": [10.0, 0.1]}, interrupt_while=str(marker))
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_batch([fleet_dir], out, stages=FAKE, jobs=1)
    landed = sorted(p.name.split("-")[0] for p in logs_dir(out).iterdir())
    assert landed == ["a0", "a1", "a2", "a3"]  # nothing half-written, nothing lost
    marker.unlink()
    resumed = run_batch([fleet_dir], out, stages=FAKE, jobs=1)
    assert sorted(Path(s.log).name for s in resumed.up_to_date) == [f"a{i}.mcap" for i in range(4)]
    assert len(resumed.ran) == 4 and len(resumed.table) == 8


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_log_over_the_time_limit_fails_alone(fleet_dir: Path, tmp_path: Path, jobs: int) -> None:
    _log(fleet_dir / "vehicle_b" / "hang.mcap", t0_ns=0, hang=True, params={})
    t = time.perf_counter()
    res = run_batch([fleet_dir], tmp_path / "out", stages=FAKE, jobs=jobs,
                    settings=BatchSettings(timeout_s=1.0))
    assert time.perf_counter() - t < 30.0  # not the 60 s of the hanging stage
    by_log = {Path(s.log).name: s for s in res.logs}
    err = by_log["hang.mcap"].error
    assert err["kind"] == "Timeout" and err["stage"] == "fit"
    assert by_log["hang.mcap"].status == "failed"
    assert "after 1 s" in err["message"]
    assert all(by_log[f"a{i}.mcap"].error is None for i in range(4))


def test_warm_up_imports_only_installed_modules(tmp_path: Path) -> None:
    """The pre-fork warm-up works outside a checkout (it imported a top-level ``pipeline``
    that only the source tree provides: ``taqs batch --jobs 2`` failed in a plain install)."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run([sys.executable, "-c", "from taqs.fleet._pipeline import warm_up; "
                        "warm_up(); import sys; print('matplotlib' in sys.modules)"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"   # the per-log stages draw no matplotlib figure


def test_warm_up_loads_the_kernels_python_calls_not_their_building_blocks() -> None:
    """A kernel only other kernels call is compiled into their cache entries: the pre-fork
    warm-up loads the kernels Python calls (measured on the demo fleet: 15 of 41, and its
    CDR and JSON logs then load none in the worker), and a building block a package exports
    (Python calls it too)."""
    import types

    from numba.core.dispatcher import Dispatcher

    from taqs.fleet._pipeline import _kernels_called_from_python

    inner = types.ModuleType("pkg._inner")
    inner.__file__ = "/x/pkg/_inner.py"
    exec("import numba\n"
         "@numba.njit\ndef part(x):\n    return x + 1\n"
         "@numba.njit\ndef shared(x):\n    return 2 * x\n"
         "@numba.njit\ndef entry(x):\n    return part(x) + shared(x)\n", inner.__dict__)
    init = types.ModuleType("pkg")
    init.__file__ = "/x/pkg/__init__.py"
    init.shared_kernel = inner.shared  # the package exports it: Python elsewhere calls it
    got = _kernels_called_from_python({"pkg": init, "pkg._inner": inner}, Dispatcher)
    assert sorted(k.py_func.__name__ for k in got) == ["entry", "shared"]


def _blas_threads(ctx: StageContext) -> None:
    """A stage writing the BLAS thread counts its worker runs with."""
    from threadpoolctl import threadpool_info

    counts = [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]
    ctx.output("blas.json").write_text(json.dumps(counts), encoding="utf-8")


def test_logs_run_with_one_blas_thread_and_the_batch_unfreezes(fleet_dir: Path,
                                                               tmp_path: Path) -> None:
    """Each log's stages run with BLAS on one thread (a batch keeps the cores busy with logs;
    a second BLAS thread on small matrices only spins), in worker processes and serially;
    the objects frozen out of the garbage collector before forking are unfrozen after."""
    import gc

    from threadpoolctl import threadpool_info

    stages = (*FAKE, Stage("blas", _blas_threads, ("blas.json",)))
    before = [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]
    for jobs in (1, 2):
        res = run_batch([fleet_dir], tmp_path / f"j{jobs}", stages=stages, jobs=jobs)
        seen = [json.loads((logs_dir(tmp_path / f"j{jobs}") / s.result / "blas.json")
                           .read_text()) for s in res.logs if s.status == "ok"]
        assert seen and all(c and set(c) == {1} for c in seen), seen
        assert gc.get_freeze_count() == 0
    # the caller's own setting is given back (a BLAS loaded meanwhile has the default too)
    assert {int(i["num_threads"]) for i in threadpool_info()
            if i["user_api"] == "blas"} == set(before)


def test_one_blas_thread_limits_every_blas_and_searches_again_after_an_extension(
        monkeypatch) -> None:
    """Inside ``one_blas_thread`` every BLAS threadpoolctl finds runs one thread, after it the
    counts are restored; the library search is reused while no extension module was imported
    and made again after one (a new extension may bring another BLAS)."""
    import types

    from threadpoolctl import threadpool_info

    import taqs.fleet._runner as runner

    def counts() -> list[int]:
        return sorted(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
    before = counts()
    with runner.one_blas_thread():
        assert counts() == [1] * len(before)
    assert counts() == before
    first = runner.blas_controller()
    assert runner.blas_controller() is first
    fake = types.ModuleType("taqs_fake_extension")
    fake.__file__ = "/nowhere/taqs_fake_extension.cpython-311-x86_64-linux-gnu.so"
    monkeypatch.setitem(sys.modules, "taqs_fake_extension", fake)
    again = runner.blas_controller()
    assert again is not first and runner.blas_controller() is again
    with runner.one_blas_thread():
        assert counts() == [1] * len(before)
