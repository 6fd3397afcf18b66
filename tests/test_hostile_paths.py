"""Paths, text and faults of issue 17: inputs never written, text that is not text, full
disks, closed pipes, killed writers, symlink loops and FIFOs, many channels. Built from a
small synthetic log; each asserts the exit code and the one-line message."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from taqs import flightlog
from taqs.flightlog._atomic import atomic_output, atomic_outputs, sweep_stale_temporaries
from taqs.flightlog._synthetic import synthetic_flight
from taqs.cli._common import safe_text
from taqs.errors import ConfigError


def _taqs(*args: str, timeout: float = 300, **kw) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["taqs", *map(str, args)], check=False, capture_output=True,
                          text=True, timeout=timeout, **kw)


def _error_line(r: subprocess.CompletedProcess[str], code: int, *texts: str) -> str:
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    for t in texts:
        assert t in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("paths")
    p = d / "flight.mcap"
    f = synthetic_flight(3.0, np.random.default_rng(9))
    f.metadata.setdefault("taqs.vehicle", {})["vehicle_id"] = "\x1b]0;pwned\x07\x1b[31mred$\\frac$"
    flightlog.write_flight(f, p, encoding="ros2")
    return p


# --------------------------------------------------------------------------- 3: overlap

def test_ekf_replay_csv_over_an_input_is_refused(log: Path, tmp_path: Path) -> None:
    """--out flight.mcap --csv writes flight.csv: an input of that name is not replaced."""
    src = tmp_path / "flight.csv"
    src.write_text("t_s\n0\n")
    before = src.read_bytes()
    _error_line(_taqs("ekf-replay", src, "--out", tmp_path / "flight.mcap", "--csv"), 4,
                "would overwrite the input")
    assert src.read_bytes() == before


@pytest.mark.parametrize("kind", ["same", "symlink", "hardlink"])
def test_config_params_and_gains_outputs_are_refused(log: Path, tmp_path: Path,
                                                     kind: str) -> None:
    cfg = tmp_path / "N.toml"
    cfg.write_text("gravity_m_s2 = 9.81\n")
    out = tmp_path / "out.toml"
    if kind == "same":
        out = cfg
    elif kind == "symlink":
        out.symlink_to(cfg)
    else:
        os.link(cfg, out)
    _error_line(_taqs("ekf-replay", log, "--config", cfg, "--out", out), 4,
                "would overwrite the input", str(cfg))
    assert cfg.read_text() == "gravity_m_s2 = 9.81\n"
    params = tmp_path / "P.json"
    params.write_text("{}")
    _error_line(_taqs("report", log, "--params", params, "--out", params), 4,
                "would overwrite the input")
    _error_line(_taqs("report", log, "--gains", cfg, "--out", tmp_path / "r.html",
                      "--summary", out), 4, "would overwrite the input")
    assert params.read_text() == "{}"


def test_export_never_writes_one_table_over_another(tmp_path: Path) -> None:
    f = synthetic_flight(1.0, np.random.default_rng(2), topics=["/imu", "/sonar"])
    f.topics["imu"] = f.topics["/imu"].copy()
    f.types["imu"] = f.types["/imu"]
    p = tmp_path / "two.mcap"
    flightlog.write_flight(f, p)
    _error_line(_taqs("export", p, "--out", tmp_path / "t"), 4,
                "topics '/imu' and 'imu' would both be written there")
    assert not list((tmp_path / "t").glob("*.parquet"))
    g = synthetic_flight(1.0, np.random.default_rng(2), topics=["/imu"])
    g.topics["/merged"] = g.topics["/imu"].copy()
    g.types["/merged"] = g.types["/imu"]
    q = tmp_path / "merged.mcap"
    flightlog.write_flight(g, q)
    _error_line(_taqs("export", q, "--out", tmp_path / "m"), 4, "'/merged' and 'merged table'")
    r = _taqs("export", q, "--out", tmp_path / "m", "--no-merged")
    assert r.returncode == 0, r.stderr


def test_export_into_the_folder_of_an_input_named_like_a_table(tmp_path: Path) -> None:
    f = synthetic_flight(1.0, np.random.default_rng(2), topics=["/imu"])
    p = tmp_path / "imu.parquet"  # a log (MCAP bytes) named like the /imu table
    flightlog.write_flight(f, p)
    before = p.read_bytes()
    _error_line(_taqs("export", p, "--out", tmp_path), 4, "would overwrite the input")
    assert p.read_bytes() == before


# --------------------------------------------------------------------------- 4: text

def test_safe_text_escapes_controls() -> None:
    assert safe_text("a\x1b[31mb\x07c\rd\x9be") == "a\\x1b[31mb\\x07c\\x0dd\\x9be"
    assert safe_text("line\nnext\tcol") == "line\nnext\tcol"
    assert safe_text("x\ny", newlines=False) == "x\\x0ay"


def test_inspect_prints_no_escape_sequence(log: Path) -> None:
    r = _taqs("inspect", log)
    assert r.returncode == 0, r.stderr
    assert "\x1b" not in r.stdout and "\x07" not in r.stdout
    assert "\\x1b]0;pwned\\x07" in r.stdout
    r = _taqs("inspect", log, "--json")
    assert r.returncode == 0 and "\x1b" not in r.stdout  # JSON escapes it (\u001b)


def test_error_messages_escape_controls(tmp_path: Path) -> None:
    bad = tmp_path / "x\x1b[2Jy.mcap"
    bad.write_bytes(b"not mcap at all")
    line = _error_line(_taqs("inspect", bad), 2, "not an MCAP file")
    assert "\x1b" not in line and "\\x1b[2J" in line


def test_plots_take_log_text_literally() -> None:
    """A vehicle id or file name like ``$\\frac$`` is text, not mathtext (it crashed report
    and batch with ParseSyntaxException)."""
    from taqs.report._plots import Series, time_plot
    t = np.linspace(0, 1, 20)
    uri = time_plot([(r"$\frac$ (m)", [Series(t, t, label=r"$\frac$ id")])],
                    title=r"vehicle $\frac$ $x^$")
    assert uri.startswith("data:image/svg+xml")


def test_report_with_mathtext_vehicle_id(log: Path, tmp_path: Path) -> None:
    out = tmp_path / "$\\frac$.html"
    r = _taqs("report", log, "--out", out, "--no-ekf", "--no-identify", "--no-replay",
              "--what-if", "none", timeout=600)
    assert r.returncode == 0, r.stderr
    assert "\x1b" not in r.stderr
    assert out.read_text().startswith("<!DOCTYPE html>")


# --------------------------------------------------------------------------- 5: faults

def _limit_file_size(n: int):
    def f() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (n, n))
    return f


@pytest.mark.parametrize("cmd", [
    ["export", "{log}", "--out", "{tmp}/t", "--format", "csv"],
    ["ekf-replay", "{log}", "--out", "{tmp}/e.mcap", "--csv"],
    ["import-ulog", "{ulog}", "--out", "{tmp}/u.mcap"],
    ["simulate", "hover", "--duration", "3", "--out", "{tmp}/s.mcap"],
])
def test_full_disk_is_exit_4_and_leaves_nothing(log: Path, tmp_path: Path,
                                                cmd: list[str]) -> None:
    """ulimit -f: every write beyond the limit fails with EFBIG (Python ignores SIGXFSZ)."""
    ulog = Path(__file__).resolve().parent.parent / "data" / "real" / "ulog" / \
        "pyulog_sample_appended_multiple_fmuv4pro.ulg"
    args = [a.format(log=log, tmp=tmp_path, ulog=ulog) for a in cmd]
    r = subprocess.run(["taqs", *args], check=False, capture_output=True, text=True,
                       timeout=600, preexec_fn=_limit_file_size(20_000))
    _error_line(r, 4, "cannot write the output")
    left = [p.name for p in tmp_path.rglob("*") if p.is_file()]
    assert left == [], left  # no partial output, no temporary


def test_inspect_into_a_closed_pipe_ends_quietly(log: Path) -> None:
    p = subprocess.Popen(["taqs", "inspect", str(log)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    assert p.stdout is not None
    p.stdout.read(10)
    p.stdout.close()  # as `| head -c 10`
    _, err = p.communicate(timeout=120)
    assert p.returncode in (0, 141) and b"Traceback" not in err and b"BrokenPipe" not in err, err


def test_permission_error_anywhere_is_exit_4(log: Path, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """A PermissionError / ENOSPC (an immutable or read-only --out, a full disk, whoever
    raises it) is exit 4 with one line, not an internal error."""
    from taqs.cli import _cmd_inspect as cmd_inspect
    from taqs.cli import main as cli_main

    for err in (PermissionError(13, "Permission denied", str(tmp_path / "res")),
                OSError(28, "No space left on device", str(tmp_path / "res"))):
        def boom(args: object, err: OSError = err) -> int:
            raise err
        monkeypatch.setattr(cmd_inspect, "run", boom)
        assert cli_main.main(["inspect", str(log)]) == 4
        line = capsys.readouterr().err.strip()
        assert line.count("\n") == 0 and "cannot write the output" in line and "res" in line


def test_stale_temporaries_of_a_killed_writer_are_swept(tmp_path: Path) -> None:
    target = tmp_path / "est.mcap"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".est.mcap.{dead.pid}.abc123.tmp"
    stale.write_bytes(b"x" * 100)
    live = tmp_path / f".est.mcap.{os.getpid()}.def456.tmp"
    live.write_bytes(b"y")
    with atomic_output(target) as fh:
        fh.write(b"data")
    assert not stale.exists() and live.exists() and target.read_bytes() == b"data"
    assert sweep_stale_temporaries(target) == []


def test_killed_ekf_replay_leaves_no_temporaries_after_the_next_run(log: Path,
                                                                    tmp_path: Path) -> None:
    out = tmp_path / "est.mcap"
    p = subprocess.Popen(["taqs", "ekf-replay", str(log), "--out", str(out), "--csv"],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not list(tmp_path.glob(".est.*.tmp")) \
            and p.poll() is None:
        time.sleep(0.01)
    p.kill()
    p.wait()
    r = _taqs("ekf-replay", log, "--out", out, "--csv")
    assert r.returncode == 0, r.stderr
    assert sorted(x.name for x in tmp_path.iterdir()) == ["est.csv", "est.mcap"]


def test_sweep_removes_temporaries_of_temporaries_of_dead_writers(tmp_path: Path) -> None:
    """ekf-replay stages EST.mcap with atomic_outputs and write_flight writes that staged file
    atomically too: a kill there leaves '..est.mcap.PID.x.tmp.PID.y.tmp' (seen in CI)."""
    from taqs.flightlog._atomic import sweep_stale_temporaries
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    live = os.getpid()
    names = [f".est.mcap.{dead.pid}.a1.tmp", f"..est.mcap.{dead.pid}.b2.tmp.{dead.pid}.c3.tmp",
             f".est.mcap.{live}.d4.tmp", f"..est.mcap.{live}.e5.tmp.{live}.f6.tmp",
             "est.mcap"]
    for n in names:
        (tmp_path / n).write_bytes(b"x")
    removed = sorted(p.name for p in sweep_stale_temporaries(tmp_path / "est.mcap"))
    assert removed == sorted(names[:2])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[2:])


def test_atomic_outputs_all_or_none(tmp_path: Path) -> None:
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("old a")
    with pytest.raises(OSError), atomic_outputs([a, b]) as (ta, tb):
        assert ta is not None and tb is not None
        ta.write_text("new a")
        raise OSError(28, "No space left on device")
    assert a.read_text() == "old a" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]
    (tmp_path / "d").mkdir()
    with pytest.raises(ConfigError, match="a folder is in its place"), \
            atomic_outputs([a, tmp_path / "d"]):
        pass
    assert a.read_text() == "old a"


def test_glob_follows_no_symlink_loop_and_skips_fifos(log: Path, tmp_path: Path) -> None:
    from taqs.fleet import find_logs
    root = tmp_path / "logs"
    (root / "a").mkdir(parents=True)
    (root / "a" / "f.mcap").write_bytes(log.read_bytes())
    (root / "a" / "loop").symlink_to(root)
    os.mkfifo(root / "pipe.mcap")
    found = find_logs([str(root / "**" / "*.mcap")])
    assert [f.path.name for f in found] == ["f.mcap"]
    assert [f.path.name for f in find_logs([str(root)])] == ["f.mcap"]


def test_batch_workers_die_with_their_parent(log: Path, tmp_path: Path) -> None:
    from taqs.fleet._executors import _die_with_parent
    code = ("import os, sys, time\n"
            "from taqs.fleet._executors import _die_with_parent\n"
            "pid = os.fork()\n"
            "if pid == 0:\n"
            "    _die_with_parent()\n"
            "    time.sleep(60)\n"
            "    os._exit(0)\n"
            "print(pid, flush=True)\n"
            "time.sleep(60)\n")
    assert callable(_die_with_parent)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None
    child = int(p.stdout.readline())
    time.sleep(0.5)
    p.send_signal(signal.SIGKILL)
    p.wait()
    p.stdout.close()
    for _ in range(100):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("the worker outlived its killed parent")


# --------------------------------------------------------------------------- 6: slow paths

def test_many_channels_are_counted_not_each_decoded(tmp_path: Path) -> None:
    from mcap.writer import CompressionType, Writer

    from taqs.flightlog._reader import MAX_EXTRA_CHANNELS, read_log
    base = tmp_path / "base.mcap"
    flightlog.write_flight(synthetic_flight(0.2, np.random.default_rng(1), topics=["/imu"]),
                           base)
    from mcap.reader import make_reader
    with open(base, "rb") as fh:
        r = make_reader(fh)
        s = r.get_summary()
        sc = next(iter(s.schemas.values()))
        msg = next(m for _, _, m in r.iter_messages())
    n = MAX_EXTRA_CHANNELS + 300
    p = tmp_path / "many.mcap"
    with open(p, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(sc.name, sc.encoding, sc.data)
        for i in range(n):
            cid = w.register_channel(f"/extra_{i}", "cdr", sid)
            w.add_message(cid, log_time=msg.log_time + i, data=msg.data,
                          publish_time=msg.log_time + i)
        w.finish()
    res = read_log(p)
    assert len(res.flight.topics) == MAX_EXTRA_CHANNELS
    assert sum(res.scan.message_counts.values()) == n  # every channel still counted
    nd = [f for f in res.flight.findings if f.code == "channels_not_decoded"]
    assert nd and nd[0].message.startswith("300 channel(s)")


def test_work_folders_of_killed_batch_workers_are_swept(tmp_path: Path) -> None:
    import tempfile

    from taqs.fleet._runner import sweep_dead_work_dirs
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = Path(tempfile.mkdtemp(prefix=f"taqs-fleet-{dead.pid}-"))
    (stale / "x.json").write_text("{}")
    mine = Path(tempfile.mkdtemp(prefix=f"taqs-fleet-{os.getpid()}-"))
    try:
        assert stale in sweep_dead_work_dirs()
        assert not stale.exists() and mine.exists()
    finally:
        mine.rmdir()
