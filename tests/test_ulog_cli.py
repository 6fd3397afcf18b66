"""``taqs import-ulog`` end to end: files, exit codes, one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from taqs.flightlog import read_flight
from taqs.cli.main import main

ULOG_DIR = Path(__file__).resolve().parent.parent / "data" / "real" / "ulog"
QUAD = ULOG_DIR / "pyulog_sample_appended_multiple_fmuv4pro.ulg"
VTOL = ULOG_DIR / "pyulog_sample_log_small_cubeorange_vtol.ulg"


@pytest.mark.parametrize("encoding", ["ros2", "json"])
def test_import_writes_a_profile_log(tmp_path: Path, capsys, encoding: str) -> None:
    out = tmp_path / "quad.mcap"
    assert main(["import-ulog", str(QUAD), "--out", str(out), "--encoding", encoding]) == 0
    fl = read_flight(out)
    assert fl.encoding == encoding and len(fl.require("/imu")) == 2373
    assert fl.metadata["taqs.vehicle"]["control_units"] == "normalised"
    err = capsys.readouterr().err
    assert "ulog_appended_data" in err and "/imu 2373" in err


def test_non_multicopter_is_refused_with_exit_7(tmp_path: Path, capsys) -> None:
    out = tmp_path / "vtol.mcap"
    assert main(["import-ulog", str(VTOL), "--out", str(out)]) == 7
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("taqs: error: ") and "not a multicopter" in err[0]
    assert not out.exists()
    assert main(["import-ulog", str(VTOL), "--out", str(out), "--force", "-q"]) == 0
    assert out.exists()


def test_bad_inputs(tmp_path: Path, capsys) -> None:
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"\x00" * 100)
    assert main(["import-ulog", str(junk), "--out", str(tmp_path / "o.mcap")]) == 2
    assert "not a ULog file" in capsys.readouterr().err
    assert main(["import-ulog", str(QUAD), "--out", str(QUAD)]) == 4  # would clobber the input
    assert main(["import-ulog", str(QUAD), "--out", str(tmp_path / "no" / "o.mcap")]) == 4
    with pytest.raises(SystemExit) as ei:  # argparse exits on usage errors
        main(["import-ulog", str(QUAD)])  # --out is required
    assert ei.value.code == 64
