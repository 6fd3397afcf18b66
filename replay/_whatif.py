"""What-if replays: the same flight flown by other controllers or on perturbed models.

* ``pd`` and ``robust``: PD alone against PD plus the robust compensator (the paper's point);
* ``b_<channel>_<sign>``: each b_i of the identified model moved by ``+/- rho`` (relative),
  flown by the robust controller with its nominal ``b^N`` unchanged: the robustness sweep of
  Assumption 1 (``rho_i < 1``);
* ``pole_placement``: PD gains re-placed on the *identified* b_i so that each attitude channel
  has the closed-loop poles the paper's gains give on the nominal model (``s^2 + b^N k_d s +
  b^N k_p``): the design the paper intended, achieved on this vehicle.

Each case reports the paper's figures predicted for it (:mod:`replay.claims`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from taqs.replay._closed_loop import ClosedLoopResult, ReplayConfig, replay_closed_loop
from taqs.replay._disturbance import Disturbance
from taqs.replay._model import IdentifiedModel, ParamsLike, identified_model
from taqs.replay._trajectory import References, Trajectory
from taqs.errors import ConfigError

__all__ = [
    "CHANNELS",
    "WhatIfCase",
    "design_poles",
    "pd_pole_placement",
    "run_what_if",
    "what_if_cases",
]

CHANNELS = ("phi", "theta", "psi")


@dataclass(frozen=True)
class WhatIfCase:
    """One what-if replay: its name, what it changes, and the replay itself (None if it failed
    to set up, with ``message`` saying why)."""

    name: str
    description: str
    result: ClosedLoopResult | None
    message: str = ""


def design_poles(b_n: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """Closed-loop poles (3, 2) of ``s^2 + b kd s + b kp`` per attitude channel (complex)."""
    out = np.empty((3, 2), dtype=complex)
    for i in range(3):
        out[i] = np.roots([1.0, b_n[i] * kd[i], b_n[i] * kp[i]])
    return out


def pd_pole_placement(b: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PD gains placing the poles of ``x'' = b u``, ``u = -kp x - kd x'``.

    Parameters
    ----------
    b : ndarray, shape (3,)
        Input gains, rad/s^2 per N.
    poles : ndarray, shape (3, 2)
        Desired poles per channel (conjugate pairs or two real poles), 1/s.

    Returns
    -------
    kp : ndarray, shape (3,)  N/rad
    kd : ndarray, shape (3,)  N s/rad
    """
    from taqs.controller import place_attitude_gains  # python-control's acker

    b = np.asarray(b, float)
    if np.any(b <= 0):
        raise ConfigError("pd_pole_placement: every b_i must be positive")
    g = place_attitude_gains(np.asarray(poles).tolist(), b.tolist())
    return g.kp, g.kd


def what_if_cases(kind: str) -> list[str]:
    """The case names of a sweep: ``"basic"`` (PD against PD + compensator) or ``"full"``."""
    base = ["robust", "pd"]
    if kind == "none":
        return []
    if kind == "basic":
        return base
    if kind == "full":
        return base + [f"b_{c}_{s}" for c in CHANNELS for s in ("minus", "plus")] + \
            ["pole_placement"]
    raise ConfigError(f"what-if: unknown sweep {kind!r} (none, basic, full)")


def run_what_if(recorded: Trajectory, refs: References, params: ParamsLike,
                metadata: Mapping[str, Any], make_controller: Callable[..., Any],
                gains: Any, *, kind: str = "full", rho: float = 0.3,
                config: ReplayConfig | None = None,
                reuse: Mapping[str, ClosedLoopResult] | None = None,
                disturbance: Disturbance | None = None,
                progress: Callable[[int, int], None] | None = None,
                feedback_error: Callable[[np.ndarray], np.ndarray] | None = None
                ) -> list[WhatIfCase]:
    """Run the what-if sweep ``kind``.

    Parameters
    ----------
    make_controller : callable
        ``make_controller(gains, use_compensator) -> RobustController`` (a fresh controller).
    gains : controller.ControllerGains
        The gains of the flight (the sweep's baseline).
    rho : float
        Relative move of each b_i, in (0, 1).
    disturbance : Disturbance, optional
        The flight's equivalent disturbance, injected in every case (the same air).
    feedback_error : callable, optional
        ``feedback_error(t_s) -> (n, 12)``: the flight computer's estimate error fed to each
        case's controller (a realisation of the fitted process: a what-if flies another
        trajectory than the recording, :mod:`replay.feedback`).
    reuse : mapping, optional
        Case name -> a replay already run with exactly that case's settings (the flight's own
        closed-loop replay), used instead of running it again.
    """
    if not (0.0 < rho < 1.0):
        raise ConfigError(f"what-if: rho must lie in (0, 1), not {rho!r}")
    config = config or ReplayConfig()
    names = what_if_cases(kind)
    out: list[WhatIfCase] = []
    base_model = identified_model(params, metadata)
    for j, name in enumerate(names):
        model: IdentifiedModel = base_model
        g = gains
        use_sc = True
        if name == "robust":
            desc = "PD + robust compensator on the identified model"
        elif name == "pd":
            desc, use_sc = "PD alone on the identified model", False
        elif name.startswith("b_"):
            _, ch, sign = name.split("_")
            i = CHANNELS.index(ch)
            f = 1.0 - rho if sign == "minus" else 1.0 + rho
            scale = [1.0, 1.0, 1.0]
            scale[i] = f
            desc = f"b_{ch} x {f:g} (rho = {rho:g}), PD + compensator"
            try:
                model = identified_model(params, metadata,
                                         b_scale=(scale[0], scale[1], scale[2]))
            except ConfigError as exc:
                out.append(WhatIfCase(name, desc, None, str(exc)))
                continue
        else:
            ag = gains.attitude
            ctrl0 = make_controller(gains, True)
            b_n = np.asarray(ctrl0.vehicle.b_n, float)
            poles = design_poles(b_n, ag.kp, ag.kd)
            kp, kd = pd_pole_placement(base_model.b, poles)
            att = dataclasses.replace(ag, k1p=float(kp[0]), k2p=float(kp[1]), k3p=float(kp[2]),
                                      k1d=float(kd[0]), k2d=float(kd[1]), k3d=float(kd[2]))
            g = dataclasses.replace(gains, attitude=att)
            desc = ("PD gains placed on the identified b for the paper's nominal poles: "
                    + ", ".join(f"k{i + 1}p={kp[i]:.3g}, k{i + 1}d={kd[i]:.3g}"
                                for i in range(3)))
        if reuse and name in reuse:
            out.append(WhatIfCase(name, desc, reuse[name], reuse[name].message))
            if progress is not None:
                progress(j + 1, len(names))
            continue
        try:
            res = replay_closed_loop(recorded, refs, model, make_controller(g, use_sc),
                                     config=config, controller_name="robust" if use_sc else "pd",
                                     label=name, disturbance=disturbance,
                                     feedback_error=feedback_error)
            out.append(WhatIfCase(name, desc, res, res.message))
        except ConfigError as exc:
            out.append(WhatIfCase(name, desc, None, str(exc)))
        if progress is not None:
            progress(j + 1, len(names))
    return out
