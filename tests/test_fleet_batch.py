"""``taqs batch`` with the toolkit's real stages on a small fleet of sample flights.

The fleet: four short cropped copies of the bundled peer flights on two vehicles
(``fleet.demo``), the simulator's identification flight (its truth is known), one real PX4 ULog
(imported first) and one log broken on purpose (no metadata, so its vehicle is its folder's
name). One batch runs on local processes and one on a
LocalCluster with two workers; both must give the same table, and a rerun must do no work.
The batches are module-scoped: each test reads their results.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pandas as pd
import pytest

from taqs.fleet import BatchSettings, _pipeline as pipeline, run_batch
from taqs.fleet._demo import make_demo_fleet
from taqs.fleet._results import logs_dir
from taqs.cli.main import main

DATA = Path(__file__).resolve().parent.parent / "data"
SOURCES = [DATA / "peer" / "hover_robust_ros2.mcap", DATA / "peer" / "takeoff_landing_json.mcap"]
ULOG = DATA / "real" / "ulog" / "pyulog_sample_appended_multiple_fmuv4pro.ulg"
EXCITATION = DATA / "samples" / "excitation.mcap"  # the simulator's identification flight
DURATION_S = 12.0  # short flights keep the module fast; long enough to take off and hover
#: the per-log HTML report is the slowest stage; the batches skip it, one test runs it
FAST = BatchSettings(report=False)


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fleet") / "flights"
    make_demo_fleet(SOURCES, d, vehicles=2, flights_per_vehicle=2, duration_s=DURATION_S)
    (d / "px4").mkdir()
    shutil.copy(ULOG, d / "px4" / ULOG.name)
    (d / "sim").mkdir()
    shutil.copy(EXCITATION, d / "sim" / EXCITATION.name)
    # broken on purpose: the first 4 kB of a good log, then garbage
    good = (d / "veh1" / "flight1.mcap").read_bytes()
    (d / "veh2" / "broken.mcap").write_bytes(good[:16] + b"\x00garbage" * 512)
    return d


@pytest.fixture(scope="module")
def local(fleet_dir: Path):
    return run_batch([fleet_dir], fleet_dir.parent / "local", jobs=2, settings=FAST)


@pytest.fixture(scope="module")
def on_dask(fleet_dir: Path):
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        return run_batch([fleet_dir], fleet_dir.parent / "dask", dask=client, settings=FAST)


def test_every_log_has_results_and_the_broken_one_its_error(local, fleet_dir: Path) -> None:
    by_log = {f"{Path(s.log).parent.name}/{Path(s.log).name}": s for s in local.logs}
    assert len(by_log) == 7
    broken = by_log["veh2/broken.mcap"]
    assert broken.status == "failed"
    assert broken.error["stage"] == "read" and broken.error["exit_code"] == 2
    assert "broken.mcap" in broken.error["message"] and "\n" not in broken.error["message"]
    for name in ("veh1/flight1.mcap", "veh1/flight2.mcap", "veh2/flight1.mcap"):
        assert by_log[name].status == "ok", by_log[name].error
    t = local.table
    demo = t[t["vehicle"].str.startswith("demo")]
    assert sorted(demo["vehicle"]) == ["demo-01", "demo-01", "demo-02", "demo-02"]
    assert (demo["vehicle_source"] == "metadata").all() and demo["date"].notna().all()
    # parameters with standard errors, the fit, EKF consistency, the paper's figures
    ok = demo[demo["status"] == "ok"]
    assert len(ok) == 4
    hover = ok[ok["case"] == "hover"]
    assert len(hover) == 2
    for col in ("b_phi", "b_theta", "b_psi"):
        assert (hover[col] > 0).all() and (hover[f"{col}_std"] > 0).all()
    # the 12 s take-off copy is barely airborne: b_phi is not identified, so no number (NaN),
    # and the warning says why
    takeoff = ok[ok["case"] == "takeoff_landing"]
    assert takeoff["b_phi"].isna().all()
    assert takeoff["sysid_warnings"].str.contains("not_identified").all()
    # two copies of one flight on two vehicles: one answer (the pipeline is deterministic)
    assert hover["b_phi"].nunique() == 1 and hover["b_phi_std"].nunique() == 1
    assert ok["ekf_consistent"].notna().all() and ok["passed"].notna().all()
    assert any(c.startswith("claim_") and c.endswith("_pass") for c in t.columns)
    assert any(c.startswith("fit_vaf_") for c in t.columns)
    # the imported ULog: the importer names the vehicle from PX4's hardware id; the log has no
    # absolute time (boot clock, no GPS), so no date
    ulog = t[t["log"] == ULOG.name].iloc[0]
    assert ulog["vehicle"].startswith("px4") and ulog["vehicle_source"] == "metadata"
    assert ulog["status"] in ("ok", "partial") and pd.isna(ulog["date"])
    # the broken log has no metadata to read: its vehicle is its folder's name
    row = t[t["log"] == "broken.mcap"].iloc[0]
    assert row["vehicle"] == "veh2" and row["vehicle_source"] == "folder"
    # each stage's output file, and the import's MCAP for the ULog
    base = logs_dir(fleet_dir.parent / "local")
    for key, s in by_log.items():
        assert (base / s.result / "result.json").is_file()
        if s.status == "ok":
            for f in ("findings.json", "estimate.parquet", "PARAMS.json", "replay.json",
                      "claims.json"):
                assert (base / s.result / f).is_file(), (key, f)
            assert not (base / s.result / "report.html").exists()  # report=False
    assert (base / by_log[f"px4/{ULOG.name}"].result / "flight.mcap").is_file()


def test_the_identification_flight_recovers_the_truth(local) -> None:
    import json

    truth = json.loads(EXCITATION.with_suffix(".truth.json").read_text())["parameters"]
    row = local.table[local.table["log"] == EXCITATION.name].iloc[0]
    assert row["status"] == "ok" and row["case"] == "excitation"
    for name in ("b_phi", "b_theta", "b_psi", "a_phi1", "a_theta1", "a_psi1"):
        # 3 standard errors: the table carries the identification's value and its honest
        # uncertainty (a 2-sigma coverage of 90 % over seeds is sysid's own test)
        assert abs(row[name] - truth[name]["value"]) < 3.0 * row[f"{name}_std"], name
    # an excited flight: a sharp estimate (issue 12: the instrumental-variable interval
    # carries a 1 % model-error floor, measured 1.0-1.4 %)
    assert row["b_phi_std"] / row["b_phi"] < 0.02


def test_dask_gives_the_same_table(local, on_dask, fleet_dir: Path) -> None:
    assert on_dask.backend == "dask client" and len(on_dask.ran) == 7
    pd.testing.assert_frame_equal(local.table, on_dask.table)
    assert ((fleet_dir.parent / "local" / "fleet.csv").read_bytes()
            == (fleet_dir.parent / "dask" / "fleet.csv").read_bytes())


def test_rerun_does_no_work(local, fleet_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = fleet_dir.parent / "local"
    before = {p: p.stat().st_mtime_ns for p in logs_dir(out).rglob("*") if p.is_file()}
    args = ["batch", str(fleet_dir), "--out", str(out), "--no-log-reports"]
    assert main(args) == 0
    stdout = capsys.readouterr().out
    assert "7 logs: 0 analysed (0 partial), 0 failed, 7 up to date" in stdout
    after = {p: p.stat().st_mtime_ns for p in logs_dir(out).rglob("*") if p.is_file()}
    assert after == before
    # --dry-run says the same without running; other settings would run every log
    assert main([*args, "--dry-run"]) == 0
    assert "7 logs: 0 to run, 7 up to date, 0 unreadable" in capsys.readouterr().out
    assert main(["batch", str(fleet_dir), "--out", str(out), "--dry-run", "--no-smooth"]) == 0
    assert "7 logs: 7 to run, 0 up to date" in capsys.readouterr().out
    # --fail-on-error: the highest exit class among the logs with an error, one line each
    code = main([*args, "--fail-on-error"])
    err = capsys.readouterr().err
    assert "veh2/broken.mcap: read failed (exit 2)" in err.replace(str(fleet_dir) + "/", "")
    assert code == max(s.error["exit_code"] for s in local.failed)


def test_the_report_stage_writes_the_logs_report(fleet_dir: Path, tmp_path: Path) -> None:
    """The per-log report, wired: its claims table holds the same figures as the claims stage."""
    from taqs.fleet import LogTask, process_log
    from taqs.fleet._settings import file_sha256, settings_hash

    stages = tuple(st for st in pipeline.default_stages() if st.name != "replay")
    log = fleet_dir / "veh1" / "flight1.mcap"
    task = LogTask(str(log), "mcap", "x", file_sha256(str(log)), log.stat().st_size,
                   BatchSettings(), settings_hash(BatchSettings(), stages), stages)
    out = process_log(task)
    assert out.manifest["status"] == "ok", out.manifest["error"]
    assert {"report.html", "summary.json", "claims.json"} <= set(out.files)
    import json

    summary = json.loads(out.files["summary.json"])
    measured = {f"claim_{c['id']}": c["measured"] for c in summary["claims"]["items"]
                if c["passed"] is not None}
    assert measured == {c["name"]: c["measured"] for c in out.manifest["checks"]}
    assert summary["log"]["sha256"] == task.sha256


def test_cli_usage_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["batch", str(tmp_path / "nothing-here"), "--out", str(tmp_path / "o")]) == 4
    assert "no such file or folder" in capsys.readouterr().err
    assert main(["batch", str(tmp_path), "--out", str(tmp_path / "o"), "--jobs", "0"]) == 4


def test_an_ekf_config_is_applied_and_a_bad_one_fails_the_log_with_exit_4(fleet_dir: Path
                                                                          ) -> None:
    from taqs.fleet import LogTask, process_log
    from taqs.fleet._settings import file_sha256, settings_hash

    stages = tuple(st for st in pipeline.default_stages() if st.name in ("read", "ekf"))
    log = fleet_dir / "veh1" / "flight1.mcap"

    def run(toml: str):
        settings = BatchSettings(ekf_config_toml=toml)
        task = LogTask(str(log), "mcap", "x", file_sha256(str(log)), log.stat().st_size,
                       settings, settings_hash(settings, stages), stages)
        return process_log(task).manifest

    ok = run("[ekf]\nnoise_adaptation_iterations = 0\n")
    assert ok["status"] == "ok" and ok["settings"]["ekf_config_toml"].startswith("[ekf]")
    bad = run("no_such_parameter = 1\n")
    assert bad["status"] == "failed" and bad["error"]["stage"] == "ekf"
    assert bad["error"]["exit_code"] == 4 and "no_such_parameter" in bad["error"]["message"]
    assert run("this is = not toml [")["error"]["exit_code"] == 4


def test_a_bad_ekf_config_stops_the_batch_before_any_log(fleet_dir: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    cfg = tmp_path / "noise.toml"
    cfg.write_text("[ekf]\nsonar_sigma = 0.01\n")  # the field is sonar_sigma_m
    out = tmp_path / "out"
    assert main(["batch", str(fleet_dir), "--out", str(out), "--ekf-config", str(cfg)]) == 4
    assert "sonar_sigma" in capsys.readouterr().err and not out.exists()
