"""The shortcuts that keep ``identify-params``'s start light give the same numbers as the long
way round (issue 15: the command's imports and set-up, not its results, were cut)."""

from __future__ import annotations

import numpy as np
import pytest

from taqs.estimation import EkfConfig, chi2_ppf
from taqs.estimation._config import _CHI2_PPF


def test_chi2_table_is_scipys() -> None:
    # exact: the table is what scipy computes, stored with repr's 17 significant digits
    from scipy.special import gammaincinv

    for (p, dof), value in _CHI2_PPF.items():
        assert value == float(2.0 * gammaincinv(np.asarray(dof, float) / 2.0, p)), (p, dof)
        assert type(chi2_ppf(p, dof)) is np.float64


@pytest.mark.parametrize("dof", [1, 2, 3])
def test_the_defaults_hit_the_table(dof: int) -> None:
    cfg = EkfConfig()
    a = (1.0 - cfg.nis_probability) / 2.0
    for p in (cfg.gate_probability, 0.5, a, 1.0 - a):
        assert (p, dof) in _CHI2_PPF
    # off the table (another probability, an array): scipy's formula, as before
    from scipy.special import gammaincinv

    assert chi2_ppf(0.99, dof) == 2.0 * gammaincinv(dof / 2.0, 0.99)
    np.testing.assert_array_equal(chi2_ppf(np.array([0.5, 0.9999]), dof),
                                  2.0 * gammaincinv(dof / 2.0, np.array([0.5, 0.9999])))


def test_reading_a_cdr_log_imports_no_json_stack_nor_writers() -> None:
    # the JSON chunk path, ULog import, writers and the controller load on first use only
    import subprocess
    import sys

    code = ("import sys; import taqs.pipeline; from taqs.flightlog import read_flight; "
            "f = read_flight('data/samples/excitation.mcap'); "
            "print(sorted(m for m in ('taqs.flightlog._jsonnum', 'taqs.flightlog._jsonfast', "
            "'taqs.flightlog._writer', 'taqs.flightlog._ulog', 'taqs.controller') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_lazy_flightlog_names_resolve() -> None:
    import taqs.flightlog as fl
    from taqs.flightlog._merge import MAX_GAP_PERIODS
    from taqs.flightlog._writer import write_flight

    assert fl.write_flight is write_flight and fl.MAX_GAP_PERIODS == MAX_GAP_PERIODS
    with pytest.raises(AttributeError, match="no_such_name"):
        fl.no_such_name  # noqa: B018
