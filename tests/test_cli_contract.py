"""The command-line contract, over every command, run as a user runs it.

For bad input each command must: exit with the documented code (core/errors.py: 2 unusable
log, 3 missing topic or field, 4 bad argument/configuration/output, 64 usage), print exactly
one line on stderr (argparse usage errors: the usage, then one error line) that names the
file, topic or option and the reason, show no traceback, leave no output and no temporary
file behind, and leave the input's bytes and mtime untouched. A truncated log still works
and says what was lost. Every ``--help`` has an example; with stdout and stderr not a
terminal no progress bar is drawn (and on a terminal one is: the check can fail).

Cases are made in a session folder from data/samples/excitation.mcap: a 30 s slice (and an
8 s one for the slow batch path), the slice truncated to two thirds of its bytes, the slice
without /imu, without /control, an empty file, a text file, a file of just the MCAP magic.
Most cases run in-process through ``taqs.cli.main.main`` (fast); every command also runs as
a subprocess of the installed console script, where tracebacks and exit codes really show.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from taqs import flightlog
from taqs.cli.main import COMMANDS, EXIT_USAGE, main

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "data" / "samples" / "excitation.mcap"
PEER = ROOT / "data" / "peer" / "takeoff_landing_json.mcap"
ULOG = ROOT / "data" / "real" / "ulog" / "pyulog_sample_auavx21_bench_first600k.ulg"
BIN = Path(sys.executable).parent
TAQS = BIN / "taqs"
IDENTIFY = BIN / "identify-params"

#: characters tqdm draws a bar with (a carriage return redraws it in place)
BAR_CHARS = ("\r", "\u2588", "\u258f", "%|", "it/s")


# --------------------------------------------------------------------------- inputs

def _slice(flight: flightlog.Flight, t_end_s: float, drop: tuple[str, ...] = ()
           ) -> flightlog.Flight:
    """The first ``t_end_s`` seconds of ``flight`` without the topics ``drop``."""
    topics = {k: v[v.index <= t_end_s].copy() for k, v in flight.topics.items()
              if k not in drop}
    return flightlog.Flight(topics=topics, t0_ns=flight.t0_ns, metadata=flight.metadata,
                            types={k: v for k, v in flight.types.items() if k not in drop},
                            encoding=flight.encoding)


@pytest.fixture(scope="session")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every input case by name; the files are never to change (each test checks it)."""
    d = tmp_path_factory.mktemp("contract_inputs")
    flight = flightlog.read_flight(SAMPLE)
    paths = {name: d / f"{name}.mcap" for name in
             ("short", "noimu", "nocontrol", "tiny", "empty", "text", "magic", "junk", "trunc",
              "tinytrunc")}
    flightlog.write_flight(_slice(flight, 30.0), paths["short"])
    flightlog.write_flight(_slice(flight, 30.0, ("/imu",)), paths["noimu"])
    flightlog.write_flight(_slice(flight, 30.0, ("/control",)), paths["nocontrol"])
    flightlog.write_flight(_slice(flight, 8.0), paths["tiny"])
    from test_flightlog_bad_inputs import rewrite  # the log-editing helper

    # a schema without a field the profile needs (/imu linear_acceleration misspelt)
    field, misspelt = (b"geometry_msgs/Vector3 linear_acceleration\n",
                       b"geometry_msgs/Vector3 linear_accelerXtion\n")
    paths["nofield"] = rewrite(paths["tiny"], d / "nofield.mcap",
                               schema_fn=lambda topic, name, data: data.replace(field, misspelt))
    assert paths["nofield"].read_bytes() != paths["tiny"].read_bytes()
    for whole, cut in (("short", "trunc"), ("tiny", "tinytrunc")):
        data = paths[whole].read_bytes()
        paths[cut].write_bytes(data[: len(data) * 2 // 3])  # ends inside a chunk
    paths["empty"].write_bytes(b"")
    paths["text"].write_text("time,roll,pitch\n0.0,0.1,0.2\n", encoding="utf-8")
    paths["magic"].write_bytes(b"\x89MCAP0\r\n")
    junk = np.random.default_rng(7).bytes(5000)
    paths["junk"].write_bytes(b"\x89MCAP0\r\n" + junk)  # the magic, then garbage
    paths["missing"] = d / "no_such_flight.mcap"
    ulog = ULOG.read_bytes()
    paths["ulog"] = d / "bench.ulg"
    paths["ulog"].write_bytes(ulog)
    paths["trunc_ulog"] = d / "bench_cut.ulg"
    paths["trunc_ulog"].write_bytes(ulog[: len(ulog) // 2])
    paths["ulog_head"] = d / "header_only.ulg"
    paths["ulog_head"].write_bytes(ulog[:16])  # the ULog file header, no definitions
    peer = PEER.read_bytes()
    paths["peer_cut"] = d / "peer_cut.mcap"
    paths["peer_cut"].write_bytes(peer[:400_000])  # the independent recorder's JSON log, cut
    paths["bad_toml"] = d / "noise.toml"
    paths["bad_toml"].write_text("sonar_sigma_m = [oops\n", encoding="utf-8")
    paths["bad_key_toml"] = d / "gains.toml"
    paths["bad_key_toml"].write_text("no_such_gain = 1.0\n", encoding="utf-8")
    paths["bad_json"] = d / "params.json"
    paths["bad_json"].write_text("{\"parameters\": ", encoding="utf-8")
    return paths


# --------------------------------------------------------------------------- running

@dataclass(frozen=True)
class Ran:
    rc: int
    out: str
    err: str


def run_sub(argv: list[str], cwd: Path, exe: Path = TAQS) -> Ran:
    """The installed console script in a subprocess, stdin/stdout/stderr not terminals."""
    p = subprocess.run([str(exe), *map(str, argv)], capture_output=True, text=True,
                       stdin=subprocess.DEVNULL, cwd=cwd, timeout=300, check=False)
    return Ran(p.returncode, p.stdout, p.stderr)


def run_in(argv: list[str], capsys: pytest.CaptureFixture[str]) -> Ran:
    """``taqs.cli.main.main`` in this process (argparse's exit becomes the return code)."""
    capsys.readouterr()
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse: usage errors and --help
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    return Ran(rc, cap.out, cap.err)


def snapshot(*paths: Path) -> dict[Path, tuple[str, int] | None]:
    """sha256 and mtime of each input (None when it does not exist)."""
    snap: dict[Path, tuple[str, int] | None] = {}
    for p in paths:
        snap[p] = ((hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
                   if p.is_file() else None)
    return snap


def tree(folder: Path) -> set[str]:
    """Every file and folder below ``folder`` (hidden ones too), relative."""
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def assert_one_line_error(r: Ran, code: int, *names: object, usage: bool = False) -> str:
    """The failure contract on stderr; returns the error line."""
    assert "Traceback" not in r.err and "Traceback" not in r.out, r.err
    assert r.rc == code, f"exit {r.rc}, expected {code}; stderr: {r.err!r}"
    lines = r.err.splitlines()
    if usage:  # argparse (main._Parser.error): the usage, wrapped, then one error line
        assert lines and lines[0].startswith("usage: "), r.err
        assert all(line.startswith(" ") for line in lines[1:-1]), r.err
    else:
        assert len(lines) == 1, f"stderr is not one line: {r.err!r}"
    msg = lines[-1]
    assert ": error: " in msg, msg
    for n in names:
        assert str(n) in msg, f"{n} not named in {msg!r}"
    return msg


def assert_no_bar(r: Ran) -> None:
    for c in BAR_CHARS:
        assert c not in r.err and c not in r.out, f"progress output {c!r} off a terminal"


# --------------------------------------------------------------------------- commands

def argv_for(cmd: str, log: Path, out: Path) -> tuple[list[object], list[Path]]:
    """A command line of ``cmd`` on ``log`` writing under ``out``; and its output paths."""
    if cmd == "inspect":
        return ["inspect", log], []
    if cmd == "export":
        return ["export", log, "--out", out / "tables"], [out / "tables"]
    if cmd == "ekf-replay":
        return ["ekf-replay", log, "--out", out / "est.mcap"], [out / "est.mcap"]
    if cmd == "identify-params":
        return ["identify-params", log, "--out", out / "p.json"], [out / "p.json"]
    if cmd == "report":  # the fast path: the stages a case needs, no replay sweep
        return (["report", log, "--out", out / "r.html", "--summary", out / "s.json",
                 "--no-replay", "--what-if", "none"], [out / "r.html", out / "s.json"])
    if cmd == "batch":
        return (["batch", log, "--out", out / "results", "--jobs", "1", "--no-log-reports",
                 "--fail-on-error"], [out / "results"])
    if cmd == "import-ulog":
        return ["import-ulog", log, "--out", out / "x.mcap"], [out / "x.mcap"]
    if cmd == "crop":
        return ["crop", log, "--end", "1", "--out", out / "c.mcap"], [out / "c.mcap"]
    if cmd == "predict":
        return (["predict", log, "--against", log, "--out", out / "p.json", "-n", "2"],
                [out / "p.json"])
    raise AssertionError(cmd)


LOG_COMMANDS = ["inspect", "export", "ekf-replay", "identify-params", "report", "batch",
                "import-ulog", "crop", "predict"]

#: (command, input case) -> the exit code; the error line names the input file
BAD_INPUTS: dict[tuple[str, str], int] = {}
for _cmd in LOG_COMMANDS:
    for _case in ("missing", "empty", "text", "magic", "junk", "ulog_head"):
        BAD_INPUTS[_cmd, _case] = 2
BAD_INPUTS["batch", "missing"] = 4          # a path that selects no log: a bad argument
for _cmd in ("export", "ekf-replay", "identify-params", "batch"):
    BAD_INPUTS[_cmd, "noimu"] = 3
for _cmd in ("inspect", "export", "ekf-replay", "identify-params", "report", "batch", "crop",
             "predict"):
    BAD_INPUTS[_cmd, "nofield"] = 3         # a profile violation: exit 3 naming the field
BAD_INPUTS["import-ulog", "nofield"] = 2
BAD_INPUTS["identify-params", "nocontrol"] = 3
BAD_INPUTS["batch", "nocontrol"] = 3        # the identification stage fails (partial)
BAD_INPUTS["import-ulog", "noimu"] = 2      # an MCAP is not a ULog

#: the cases that also run as a subprocess: at least one per command
SUBPROCESS_CASES = {("inspect", "magic"), ("export", "noimu"), ("ekf-replay", "noimu"),
                    ("identify-params", "nocontrol"), ("report", "text"),
                    ("batch", "empty"), ("import-ulog", "magic"), ("crop", "junk"),
                    ("predict", "magic")}


def _check_bad_input(r: Ran, cmd: str, case: str, log: Path, out: Path,
                     before: dict) -> None:
    code = BAD_INPUTS[cmd, case]
    if cmd == "batch" and case != "missing":
        # a failed log is data: results/ records it; one line on stderr names log and reason
        assert "Traceback" not in r.err and r.rc == code, r.err
        lines = r.err.splitlines()
        assert len(lines) == 1 and log.name in lines[0] and f"(exit {code})" in lines[0], r.err
        assert not [p for p in tree(out) if p.endswith(".tmp")]
    else:
        msg = assert_one_line_error(r, code, log)
        if code == 3:
            assert {"noimu": "/imu", "nocontrol": "/control",
                    "nofield": "/imu: schema sensor_msgs/msg/Imu has no field "
                               "linear_acceleration"}[case] in msg
        assert tree(out) == set(), f"left behind: {tree(out)}"
    assert snapshot(log) == before


@pytest.mark.parametrize(("cmd", "case"), sorted(BAD_INPUTS))
def test_bad_input_in_process(cmd, case, logs, tmp_path, capsys):
    log, out = logs[case], tmp_path / "out"
    out.mkdir()
    before = snapshot(log)
    argv, _ = argv_for(cmd, log, out)
    _check_bad_input(run_in(argv, capsys), cmd, case, log, out, before)


@pytest.mark.parametrize(("cmd", "case"), sorted(SUBPROCESS_CASES))
def test_bad_input_subprocess(cmd, case, logs, tmp_path):
    log, out = logs[case], tmp_path / "out"
    out.mkdir()
    before = snapshot(log)
    argv, _ = argv_for(cmd, log, out)
    r = run_sub(argv, cwd=tmp_path)
    _check_bad_input(r, cmd, case, log, out, before)
    assert_no_bar(r)


def test_every_command_has_a_subprocess_case():
    assert {c for c, _ in SUBPROCESS_CASES} == set(LOG_COMMANDS)
    assert {c.replace("_", "-") for c in COMMANDS} == set(LOG_COMMANDS) | {"simulate"}


def test_debug_shows_the_traceback(logs, tmp_path):
    """The positive control of 'no traceback': --debug does show it."""
    r = run_sub(["--debug", "inspect", logs["empty"]], cwd=tmp_path)
    assert r.rc != 0 and "Traceback" in r.err and "LogUnusableError" in r.err


# ------------------------------------------------------------- missing topics, soft cases

@pytest.mark.parametrize("case", ["noimu", "nocontrol"])
def test_report_says_which_stage_lacks_a_topic(case, logs, tmp_path, capsys):
    """report still writes the report without /imu (no EKF) or /control (no identification)
    and names the missing topic on stderr, one line per stage that could not run."""
    log, out = logs[case], tmp_path / "out"
    out.mkdir()
    before = snapshot(log)
    r = run_in(["report", log, "--out", out / "r.html", "--no-replay", "--what-if", "none"]
               + (["--no-identify"] if case == "noimu" else ["--no-ekf"]), capsys)
    assert r.rc == 0, r.err
    topic = "/imu" if case == "noimu" else "/control"
    named = [line for line in r.err.splitlines() if topic in line]
    assert named and all(str(log) in line for line in named), r.err
    assert "incomplete" in r.out
    assert tree(out) == {"r.html"}
    assert snapshot(log) == before


def test_inspect_lists_a_log_without_imu(logs, capsys):
    r = run_in(["inspect", logs["noimu"], "--json"], capsys)
    assert r.rc == 0 and r.err == ""
    topics = json.loads(r.out)["topics"]
    assert "/imu" not in topics and topics["/control"]["rows"] > 0


# --------------------------------------------------------------------------- truncated

def test_inspect_truncated_lists_the_finding(logs, tmp_path):
    before = snapshot(logs["trunc"])
    r = run_sub(["inspect", logs["trunc"]], cwd=tmp_path)
    assert r.rc == 0 and r.err == "", r.err
    assert "truncated" in r.out and "data ends at t =" in r.out
    assert_no_bar(r)
    assert snapshot(logs["trunc"]) == before


def test_export_truncated_works_and_says_what_was_lost(logs, tmp_path):
    before = snapshot(logs["trunc"])
    out = tmp_path / "tables"
    r = run_sub(["export", logs["trunc"], "--out", out, "--format", "csv"], cwd=tmp_path)
    assert r.rc == 0, r.err
    lines = r.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{logs['trunc']}: error: truncated")
    assert "data ends at t =" in lines[0]
    assert {"imu.csv", "merged.csv"} <= tree(out)
    assert not [p for p in tree(out) if p.endswith(".tmp")]
    assert_no_bar(r)
    assert snapshot(logs["trunc"]) == before


def test_identify_params_truncated_works_and_says_what_was_lost(logs, tmp_path):
    before = snapshot(logs["trunc"])
    out = tmp_path / "p.json"
    r = run_sub([logs["trunc"], "--out", out], cwd=tmp_path, exe=IDENTIFY)
    assert r.rc == 0, r.err
    lost = [line for line in r.err.splitlines() if "data ends at t =" in line]
    assert len(lost) == 1 and lost[0].startswith(f"{logs['trunc']}: error: truncated"), r.err
    assert out.is_file() and tree(tmp_path) == {"p.json"}
    assert_no_bar(r)
    assert snapshot(logs["trunc"]) == before


def test_ekf_replay_truncated_says_what_was_lost(logs, tmp_path, capsys):
    out = tmp_path / "est.mcap"
    r = run_in(["ekf-replay", logs["trunc"], "--out", out, "--no-smooth"], capsys)
    assert r.rc == 0 and out.is_file(), r.err
    assert "data ends at t =" in r.err + r.out  # the truncated finding, as inspect says it


def test_report_truncated_says_what_was_lost(logs, tmp_path, capsys):
    out = tmp_path / "r.html"
    r = run_in(["report", logs["trunc"], "--out", out, "--no-ekf", "--no-identify",
                "--no-replay", "--what-if", "none"], capsys)
    assert r.rc == 0 and out.is_file(), r.err
    assert "data ends at t =" in r.err + r.out  # the truncated finding, as inspect says it


@pytest.mark.parametrize("cmd", ["inspect", "export", "report"])
def test_strict_refuses_a_truncated_log(cmd, logs, tmp_path, capsys):
    log, out = logs["trunc"], tmp_path / "out"
    out.mkdir()
    before = snapshot(log)
    argv, _ = argv_for(cmd, log, out)
    msg = assert_one_line_error(run_in([*argv, "--strict"], capsys), 5, log, "truncated")
    assert "strict" in msg
    assert tree(out) == set()
    assert snapshot(log) == before


@pytest.mark.parametrize("cmd", ["inspect", "export"])
def test_cut_peer_log_is_read_up_to_the_cut(cmd, logs, tmp_path, capsys):
    """The independent recorder's JSON log, cut at 400 kB: what is there is read, the cut is
    said (inspect: in its findings on stdout; export: one line on stderr)."""
    log, out = logs["peer_cut"], tmp_path / "out"
    out.mkdir()
    before = snapshot(log)
    argv, _ = argv_for(cmd, log, out)
    r = run_in(argv, capsys)
    assert r.rc == 0, r.err
    said = r.out if cmd == "inspect" else r.err
    assert "truncated" in said and "data ends at t =" in said
    if cmd == "export":
        assert r.err.splitlines() == [line for line in r.err.splitlines()
                                      if line.startswith(f"{log}: error: truncated")]
        assert len(r.err.splitlines()) == 1 and "merged.parquet" in tree(out / "tables")
    assert snapshot(log) == before


def test_batch_truncated_runs_and_records_the_finding(logs, tmp_path):
    """The 8 s slice, truncated: the batch goes on (identification fails: too short) and the
    log's findings.json holds the truncation."""
    log, out = logs["tinytrunc"], tmp_path / "results"
    before = snapshot(log)
    r = run_sub(["batch", log, "--out", out, "--jobs", "1", "--no-log-reports"],
                cwd=tmp_path)
    assert r.rc == 0, r.err
    assert "Traceback" not in r.err
    assert all(log.name in line for line in r.err.splitlines()), r.err
    findings = list(out.glob("logs/*/findings.json"))
    assert len(findings) == 1 and '"truncated"' in findings[0].read_text()
    assert not [p for p in tree(out) if p.endswith(".tmp")]
    assert_no_bar(r)
    assert snapshot(log) == before


def test_import_ulog_of_a_cut_ulog(logs, tmp_path):
    """A ULog has no end marker: a cut one imports what is there (and prints its findings,
    one a line, each naming the file)."""
    log, out = logs["trunc_ulog"], tmp_path / "x.mcap"
    before = snapshot(log)
    r = run_sub(["import-ulog", log, "--out", out], cwd=tmp_path)
    assert r.rc == 0, r.err
    assert all(line.startswith((str(log), str(out))) for line in r.err.splitlines()), r.err
    assert flightlog.read_flight(out).require("/imu").shape[0] > 100
    assert tree(tmp_path) == {"x.mcap"}
    assert_no_bar(r)
    assert snapshot(log) == before


# --------------------------------------------------------------------------- outputs

#: commands writing one file at --out, with the input they read
FILE_OUTPUT = {
    "ekf-replay": ("ekf-replay", "short", []),
    "identify-params": ("identify-params", "short", []),
    "report": ("report", "short", ["--no-replay", "--what-if", "none"]),
    "import-ulog": ("import-ulog", "ulog", []),
    "crop": ("crop", "short", ["--end", "1"]),
    "simulate": ("simulate", None, ["hover", "--duration", "1"]),
}


def _file_cmd(cmd: str, logs: dict[str, Path], out: Path) -> tuple[list[object], Path | None]:
    name, case, extra = FILE_OUTPUT[cmd]
    log = logs[case] if case else None
    return [name, *([log] if log else []), "--out", out, *extra], log


@pytest.mark.parametrize("cmd", sorted(FILE_OUTPUT))
def test_output_folder_that_does_not_exist(cmd, logs, tmp_path, capsys):
    out = tmp_path / "no_such_folder" / "out.file"
    argv, log = _file_cmd(cmd, logs, out)
    before = snapshot(log) if log else {}
    assert_one_line_error(run_in(argv, capsys), 4, out.parent)
    assert tree(tmp_path) == set()
    assert (snapshot(log) if log else {}) == before


@pytest.mark.parametrize("cmd", sorted(FILE_OUTPUT) + ["export", "batch"])
def test_unwritable_output(cmd, logs, tmp_path, capsys):
    """The output's folder is a file (the tests may run as root, where permissions do not
    stop a write): exit 4 naming the output, never an internal error."""
    blocker = tmp_path / "blocker"
    blocker.write_text("a file, not a folder\n")
    out = blocker / "out.file"
    if cmd in ("export", "batch"):
        argv, _ = argv_for(cmd, logs["short"], blocker)
        out = blocker / ("tables" if cmd == "export" else "results")
        log = logs["short"]
    else:
        argv, log = _file_cmd(cmd, logs, out)
    before = snapshot(log) if log else {}
    assert_one_line_error(run_in(argv, capsys), 4, out)
    assert tree(tmp_path) == {"blocker"} and blocker.read_text() == "a file, not a folder\n"
    assert (snapshot(log) if log else {}) == before


@pytest.mark.parametrize("cmd", sorted(FILE_OUTPUT))
def test_output_that_is_a_folder(cmd, logs, tmp_path, capsys):
    out = tmp_path / "a_folder"
    out.mkdir()
    argv, log = _file_cmd(cmd, logs, out)
    before = snapshot(log) if log else {}
    assert_one_line_error(run_in(argv, capsys), 4, out)
    assert tree(tmp_path) == {"a_folder"}
    assert (snapshot(log) if log else {}) == before


def test_simulate_never_leaves_a_log_without_its_truth(tmp_path, capsys):
    (tmp_path / "h.truth.json").mkdir()  # where the truth must go
    assert_one_line_error(run_in(["simulate", "hover", "--duration", "1", "--out",
                                  tmp_path / "h.mcap"], capsys), 4, "h.truth.json")
    assert tree(tmp_path) == {"h.truth.json"}


def test_simulate_removes_the_log_when_the_truth_fails(tmp_path, monkeypatch):
    """The library path (sim.make_samples uses it): the truth write fails after the log."""
    from taqs import sim
    from taqs.flightlog._atomic import OutputError
    from taqs.cli import _cmd_simulate as cmd_simulate

    result = sim.simulate("hover", 0, duration_s=1.0)

    def refuse(path, text):
        raise OutputError(f"{path}: cannot write the output (disk full)")

    monkeypatch.setattr(flightlog, "write_text_atomic", refuse)
    with pytest.raises(OutputError):
        cmd_simulate.write_simulation(result, tmp_path / "h.mcap")
    assert tree(tmp_path) == set()


@pytest.mark.parametrize("bad", ["empty", "missing"])
def test_identify_params_names_the_bad_one_of_several_logs(bad, logs, tmp_path, capsys):
    out = tmp_path / "p.json"
    r = run_in(["identify-params", logs["tiny"], logs[bad], "--out", out], capsys)
    assert_one_line_error(r, 2, logs[bad])
    assert tree(tmp_path) == set()


def test_unwritable_output_subprocess(logs, tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    out = blocker / "est.mcap"
    r = run_sub(["ekf-replay", logs["short"], "--out", out], cwd=tmp_path)
    assert_one_line_error(r, 4, out)
    assert tree(tmp_path) == {"blocker"}


@pytest.mark.parametrize("cmd", ["export", "ekf-replay", "identify-params", "report",
                                 "import-ulog", "crop"])
def test_output_that_is_the_input_is_refused(cmd, logs, tmp_path, capsys):
    """--out naming the input log: refused before anything runs; the input is untouched."""
    src = logs["ulog"] if cmd == "import-ulog" else logs["short"]
    log = tmp_path / src.name
    log.write_bytes(src.read_bytes())
    before = snapshot(log)
    r = run_in([cmd, log, "--out", log], capsys)
    assert_one_line_error(r, 4, log)
    assert snapshot(log) == before and tree(tmp_path) == {log.name}


def test_output_that_is_the_input_subprocess(logs, tmp_path):
    log = tmp_path / "flight.mcap"
    log.write_bytes(logs["short"].read_bytes())
    before = snapshot(log)
    r = run_sub(["ekf-replay", "flight.mcap", "--out", "./flight.mcap"], cwd=tmp_path)
    assert_one_line_error(r, 4, "flight.mcap", "overwrite")
    assert snapshot(log) == before and tree(tmp_path) == {"flight.mcap"}


def test_export_writes_all_tables_or_none(logs, tmp_path, capsys, monkeypatch):
    out = tmp_path / "tables"
    (out / "sonar.parquet").mkdir(parents=True)  # a folder where a table must go
    r = run_in(["export", logs["short"], "--out", out], capsys)
    assert_one_line_error(r, 4, out / "sonar.parquet")
    assert tree(out) == {"sonar.parquet"}
    # a failure while writing the third table: the two written are removed again
    from taqs.cli import _cmd_export as cmd_export

    calls = []
    real = cmd_export._write

    def fail_third(df, path, fmt):
        calls.append(path)
        if len(calls) == 3:
            raise flightlog._atomic.OutputError(f"{path}: cannot write the output (disk full)")
        real(df, path, fmt)

    monkeypatch.setattr(cmd_export, "_write", fail_third)
    out2 = tmp_path / "t2"
    assert_one_line_error(run_in(["export", logs["short"], "--out", out2], capsys), 4,
                          "disk full")
    assert len(calls) == 3 and tree(out2) == set()


def test_ekf_replay_outputs_all_or_none(logs, tmp_path, capsys):
    (tmp_path / "est.csv").mkdir()
    r = run_in(["ekf-replay", logs["tiny"], "--out", tmp_path / "est.mcap", "--csv"], capsys)
    assert_one_line_error(r, 4, tmp_path / "est.csv")
    assert tree(tmp_path) == {"est.csv"}


def test_report_outputs_all_or_none(logs, tmp_path, capsys):
    (tmp_path / "s.json").mkdir()
    r = run_in(["report", logs["tiny"], "--out", tmp_path / "r.html", "--summary",
                tmp_path / "s.json", "--no-ekf", "--no-identify", "--no-replay", "--what-if",
                "none"], capsys)
    assert_one_line_error(r, 4, tmp_path / "s.json")
    assert tree(tmp_path) == {"s.json"}


def test_export_creates_its_output_folder(logs, tmp_path, capsys):
    out = tmp_path / "a" / "b"
    r = run_in(["export", logs["short"], "--out", out, "--topics", "/imu", "/sonar"], capsys)
    assert r.rc == 0 and r.err == "", r.err
    assert tree(out) == {"imu.parquet", "sonar.parquet", "merged.parquet"}


# --------------------------------------------------------------------------- options

#: (argv with {log}/{out}/config placeholders, exit code, names in the error line, usage?)
BAD_OPTIONS = [
    (["export", "{short}", "--out", "{out}/t", "--format", "xls"], 64, ["--format", "xls"],
     True),
    (["import-ulog", "{ulog}", "--out", "{out}/x.mcap", "--encoding", "xml"], 64,
     ["--encoding", "xml"], True),
    (["ekf-replay", "{short}", "--out", "{out}/e.mcap", "--encoding", "xml"], 64,
     ["--encoding", "xml"], True),
    (["simulate", "hover", "--out", "{out}/s.mcap", "--encoding", "cdr"], 64,
     ["--encoding", "cdr"], True),
    (["batch", "{short}", "--out", "{out}/r", "--jobs", "-1"], 4, ["--jobs", "-1"], False),
    (["batch", "{short}", "--out", "{out}/r", "--jobs", "two"], 64, ["--jobs", "two"], True),
    (["batch", "{short}", "--out", "{out}/r", "--ekf-config", "{bad_toml}"], 4,
     ["{bad_toml}", "TOML"], False),
    (["batch", "{short}", "--out", "{out}/r", "--ekf-config", "{missing}"], 4,
     ["{missing}"], False),
    (["ekf-replay", "{short}", "--out", "{out}/e.mcap", "--config", "{bad_toml}"], 4,
     ["{bad_toml}", "TOML"], False),
    (["ekf-replay", "{short}", "--out", "{out}/e.mcap", "--set", "no_such_knob=1"], 4,
     ["no_such_knob"], False),
    (["report", "{short}", "--out", "{out}/r.html", "--params", "{bad_json}"], 4,
     ["{bad_json}"], False),
    (["report", "{short}", "--out", "{out}/r.html", "--gains", "{bad_key_toml}"], 4,
     ["{bad_key_toml}", "no_such_gain"], False),
    (["report", "{short}", "--out", "{out}/r.html", "--rho", "2"], 4, ["--rho"], False),
    (["simulate", "hover", "--out", "{out}/s.mcap", "--gains", "{text}"], 4, ["{text}"],
     False),
    (["simulate", "hover", "--out", "{out}/s.mcap", "--seed", "-3"], 4, ["--seed"], False),
    (["simulate", "hover", "--out", "{out}/s.mcap", "--duration", "-1"], 4, ["duration"],
     False),
    (["identify-params", "{short}", "--out", "{out}/p.json", "--validation-fraction", "2"],
     4, ["validation_fraction"], False),
    (["inspect"], 64, ["LOG"], True),
    (["export", "{short}", "--out", "{out}/t", "--topics", "/nope"], 3, ["{short}", "/nope"],
     False),
    (["report", "{short}", "--out", "{out}/r.html", "--what-if", "most"], 64, ["--what-if"],
     True),
]


def _fill(items: list[str], logs: dict[str, Path], out: Path) -> list[str]:
    subs = {f"{{{k}}}": str(v) for k, v in logs.items()} | {"{out}": str(out)}
    res = []
    for s in items:
        for k, v in subs.items():
            s = s.replace(k, v)
        res.append(s)
    return res


@pytest.mark.parametrize(("argv", "code", "names", "usage"), BAD_OPTIONS,
                         ids=[" ".join(a[0:1] + a[3:]) for a, *_ in BAD_OPTIONS])
def test_bad_option(argv, code, names, usage, logs, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    inputs = [p for p in logs.values() if p.is_file()]
    before = snapshot(*inputs)
    r = run_in(_fill(argv, logs, out), capsys)
    assert_one_line_error(r, code, *_fill(names, logs, out), usage=usage)
    assert tree(out) == set()
    assert snapshot(*inputs) == before


def test_bad_option_subprocess_simulate(tmp_path):
    r = run_sub(["simulate", "hover", "--out", "s.mcap", "--seed", "-3"], cwd=tmp_path)
    assert_one_line_error(r, 4, "--seed")
    r = run_sub(["simulate", "hovr", "--out", "s.mcap"], cwd=tmp_path)
    assert_one_line_error(r, EXIT_USAGE, "hovr", usage=True)
    assert tree(tmp_path) == set()


def test_no_command_is_a_usage_error(tmp_path):
    r = run_sub([], cwd=tmp_path)
    assert r.rc == EXIT_USAGE and "Traceback" not in r.err and "COMMAND" in r.err


# --------------------------------------------------------------------------- help, progress

@pytest.mark.parametrize("cmd", [c.replace("_", "-") for c in COMMANDS])
def test_help_has_an_example(cmd, capsys):
    r = run_in([cmd, "--help"], capsys)
    assert r.rc == 0 and r.err == ""
    assert "examples:" in r.out
    lines = r.out.splitlines()
    assert any(line.strip().startswith((f"taqs {cmd} ", f"{cmd} ")) for line in lines), r.out


def test_identify_params_console_script_errors(logs, tmp_path):
    """The console script is a command of its own: its errors say identify-params."""
    r = run_sub([logs["missing"], "--out", "p.json"], cwd=tmp_path, exe=IDENTIFY)
    msg = assert_one_line_error(r, 2, logs["missing"])
    assert msg.startswith("identify-params: error: ")
    r = run_sub([logs["short"], "--out", "p.json", "--estimator", "magic"], cwd=tmp_path,
                exe=IDENTIFY)
    assert_one_line_error(r, EXIT_USAGE, "--estimator", "magic", usage=True)
    assert tree(tmp_path) == set()


def test_identify_params_console_script_help(tmp_path):
    r = run_sub(["--help"], cwd=tmp_path, exe=IDENTIFY)
    assert r.rc == 0 and "examples:" in r.out and "identify-params flight.mcap" in r.out


def test_simulate_off_a_terminal_draws_no_bar(tmp_path):
    r = run_sub(["simulate", "hover", "--duration", "1", "--out", "h.mcap"], cwd=tmp_path)
    assert r.rc == 0, r.err
    assert tree(tmp_path) == {"h.mcap", "h.truth.json"}
    assert len(r.err.splitlines()) == 1 and "h.mcap" in r.err
    assert_no_bar(r)


def test_a_terminal_gets_a_progress_bar(logs, tmp_path):
    """The positive control of the no-bar checks: on a terminal, inspect draws one."""
    leader, follower = pty.openpty()
    # a real terminal has a size; a fresh pty is 0 x 0, where tqdm draws nothing
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    try:
        p = subprocess.Popen([str(TAQS), "inspect", str(logs["short"])], cwd=tmp_path,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                             stderr=follower)
        os.close(follower)
        seen = b""
        while True:
            ready, _, _ = select.select([leader], [], [], 60)
            if not ready:
                break
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # the terminal closed with the process
                break
            if not chunk:
                break
            seen += chunk
        assert p.wait(timeout=60) == 0
    finally:
        os.close(leader)
    assert b"reading" in seen and b"\r" in seen, seen


def test_atomic_output_error_is_a_config_error_and_an_os_error(tmp_path):
    """The library side of 'unwritable output': one error every command maps to exit 4,
    still an OSError for callers that catch that, and no temporary left."""
    from taqs.flightlog._atomic import OutputError, write_text_atomic
    from taqs.errors import ConfigError

    (tmp_path / "folder").mkdir()
    for target in (tmp_path / "folder", tmp_path / "nowhere" / "x.json"):
        with pytest.raises(OutputError, match=f"{target}: cannot write the output") as info:
            write_text_atomic(target, "{}")
        assert isinstance(info.value, ConfigError) and isinstance(info.value, OSError)
        assert info.value.exit_code == 4
    assert tree(tmp_path) == {"folder"}
