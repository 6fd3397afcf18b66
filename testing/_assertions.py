"""Assertions for identified parameters with intervals: the truth inside ``k`` standard errors."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

__all__ = ["assert_params_close", "param_table"]


def _num(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _pair(v: Any) -> tuple[float | None, float | None]:
    if isinstance(v, Mapping):
        return _num(v.get("value")), _num(v.get("std"))
    if isinstance(v, (tuple, list)) and len(v) == 2:
        return _num(v[0]), _num(v[1])
    if hasattr(v, "value"):
        return _num(v.value), _num(getattr(v, "std", None))
    return _num(v), None


def param_table(params: Any) -> dict[str, tuple[float | None, float | None]]:
    """``name -> (value, std)`` from any of the toolkit's parameter containers.

    Accepts a ``sysid.IdentificationResult``, a ``sysid.IdentifiedParams`` (``load_params``), a
    PARAMS.json document (dict with ``parameters``), or a mapping of name to a
    ``ParameterEstimate``/``ParamValue``, a ``{"value", "std"}`` dict or a ``(value, std)`` pair.
    Not identified values are None.
    """
    if hasattr(params, "parameters") and not isinstance(params, Mapping):
        params = params.parameters
    elif isinstance(params, Mapping) and isinstance(params.get("parameters"), Mapping):
        params = params["parameters"]
    if not isinstance(params, Mapping):
        raise TypeError(f"params: expected an identification result or a mapping, not "
                        f"{type(params).__name__}")
    return {str(k): _pair(v) for k, v in params.items()}


def _truth_table(truth: Any) -> dict[str, float]:
    if hasattr(truth, "truth") and hasattr(truth.truth, "identifiable"):  # sim.SimResult
        truth = truth.truth
    if hasattr(truth, "identifiable"):                                      # sim.VehicleParams
        truth = truth.identifiable()
    if isinstance(truth, Mapping) and isinstance(truth.get("parameters"), Mapping):
        truth = truth["parameters"]                                         # truth.json
    if not isinstance(truth, Mapping):
        raise TypeError(f"truth: expected a mapping of true values, not {type(truth).__name__}")
    out: dict[str, float] = {}
    for k, v in truth.items():
        x = _pair(v)[0]
        if x is not None:
            out[str(k)] = x
    return out


def assert_params_close(params: Any, truth: Any, sigmas: float = 3.0,
                        names: Iterable[str] | None = None, rtol: float = 0.0) -> None:
    """Assert that each identified parameter's interval holds the truth.

    For every compared name: ``|value - truth| <= sigmas * std + rtol * |truth|``.

    Parameters
    ----------
    params
        Identified parameters with standard errors (see :func:`param_table`).
    truth
        True values: a mapping name -> float (or ``{"value": ..}``), a truth.json document,
        a ``sim.SimResult`` or a ``sim.VehicleParams``.
    sigmas : float
        How many standard errors (> 0). 3 holds a Gaussian estimate 99.7 % of the time.
    names : iterable of str, optional
        Compare these (each must be identified, with a std, and in ``truth``). Default: every
        name that has a value and a std in ``params`` and a value in ``truth``.
    rtol : float
        A relative allowance on top of the interval (model error the std does not cover).

    Raises
    ------
    AssertionError
        Listing every parameter outside its interval (value, std, truth, distance in sigmas),
        or naming what could not be compared.
    """
    if not (sigmas > 0 and rtol >= 0):
        raise ValueError(f"sigmas must be > 0 and rtol >= 0, not {sigmas!r}, {rtol!r}")
    table = param_table(params)
    true = _truth_table(truth)
    if names is None:
        chosen = [k for k, (v, s) in table.items() if v is not None and s is not None
                  and k in true]
        if not chosen:
            raise AssertionError("assert_params_close: no parameter has a value, a std and a "
                                 f"true value (identified: {sorted(table)}; truth: "
                                 f"{sorted(true)})")
    else:
        chosen = list(names)
        missing = [k for k in chosen if k not in table or table[k][0] is None
                   or table[k][1] is None]
        no_truth = [k for k in chosen if k not in true]
        if missing or no_truth:
            raise AssertionError("assert_params_close: "
                                 + "; ".join(p for p in (
                                     f"not identified (or no std): {missing}" if missing else "",
                                     f"no true value: {no_truth}" if no_truth else "") if p))
    bad = []
    for k in chosen:
        v, s = table[k]
        assert v is not None and s is not None
        err = v - true[k]
        tol = sigmas * s + rtol * abs(true[k])
        if not abs(err) <= tol:
            z = abs(err) / s if s > 0 else math.inf
            bad.append(f"  {k}: {v:.6g} +- {s:.3g}, truth {true[k]:.6g}: off by {err:+.3g} "
                       f"({z:.1f} sigma > {sigmas:g}" + (f" + {rtol:g} rel" if rtol else "")
                       + ")")
    if bad:
        raise AssertionError(f"{len(bad)} of {len(chosen)} parameters outside their interval:\n"
                             + "\n".join(bad))
