"""Excitation design (issue 12): orthogonal multisines within the rotor limits, as a CSV."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.sysid._plan import design_multisine, plan_table
from taqs.cli.main import main


def test_multisines_are_orthogonal_and_bounded() -> None:
    t, u = design_multisine(40.0, (0.3, 0.3, 0.6))
    assert t.size == 4000 and u.shape == (4000, 3)
    # peaks as asked (Schroeder phases: the peak of one period; the fade only lowers it)
    np.testing.assert_allclose(np.abs(u).max(axis=0), (0.3, 0.3, 0.6), rtol=0.02)
    # interleaved harmonics: orthogonal over whole periods (the middle 3, away from the fades)
    m = u[500:3500]
    c = np.corrcoef(m.T)
    assert np.all(np.abs(c[np.triu_indices(3, 1)]) < 0.01), c
    assert u[0].tolist() == [0.0, 0.0, 0.0]       # no step when it starts


@pytest.mark.parametrize("precision", [0.05, 0.02, 0.01, 0.005])
def test_plan_stays_within_the_rotor_limits(precision: float) -> None:
    t, u, info = plan_table(precision, thrust_max_n=7.0, hover_n=15.0)
    # rotor i of a '+' sees u1/2 (or u2/2) and u3/4 about hover/4: 0.8 of the headroom
    worst = np.abs(u[:, 0]) / 2 + np.abs(u[:, 1]) / 2 + np.abs(u[:, 2]) / 4
    assert worst.max() <= 0.8 * 3.25 + 1e-9
    assert info["duration_s"] >= 60.0 and t[-1] == pytest.approx(info["duration_s"] - 0.01)


def test_cli_plan_writes_a_playable_csv(data_dir, tmp_path, capsys) -> None:
    """The hover has no external excitation: in the hard world it identifies no b_i (exit 6,
    no PARAMS written), and that is when a plan is needed: it is written all the same."""
    plan = tmp_path / "plan.csv"
    rc = main(["identify-params", str(data_dir / "samples" / "hover_pd.mcap"),
               "--out", str(tmp_path / "p.json"), "--plan", str(plan)])
    assert rc == 6 and not (tmp_path / "p.json").exists()
    lines = plan.read_text().splitlines()
    assert lines[0] == "t_s,u1_n,u2_n,u3_n"
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:]])
    assert np.allclose(np.diff(rows[:, 0]), 0.01)
    err = capsys.readouterr().err
    assert "plan:" in err and "excitation_advice" in err    # the log has no excitation
