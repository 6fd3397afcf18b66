"""Automatic segment selection: airborne, armed, known commands; the excitation in each.

A sample is *usable* when the vehicle is armed and airborne (height above the landed 0.11 m
by ``min_airborne_height_m``; without a height, total thrust above half its airborne level)
and its logged u1..u4 are what was applied. A rotor command at its limit (saturation) makes
the mixer change the controller's demand; when the log's u1..u4 are the mixer's output (the
linear map from the logged rotor commands holds on the saturated samples too,
:func:`applied_mask`) the sample stays (``IdentificationConfig.saturated_samples``
``"applied"``): the plant is linear in what the rotors were sent. Otherwise saturated
samples are dropped, dilated by 0.2 s for the motor lag.
Usable runs shorter than ``min_segment_s`` are dropped; each run loses ``edge_s`` at both
ends (take-off and landing transients, filter edges). Excitation is reported per channel as
the RMS of the band-passed command: a flight with segments but no excitation gets a warning.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._config import IdentificationConfig
from ._data import ChannelData

__all__ = ["LANDED_HEIGHT_M", "Segment", "applied_mask", "runs", "saturation_mask",
           "select_segments"]

LANDED_HEIGHT_M = 0.11  # sonar reading on the ground (log profile)


@dataclass(frozen=True)
class Segment:
    """One contiguous stretch of a flight used for identification."""

    flight: str
    t_start_s: float
    t_end_s: float
    n_samples: int
    excitation_rms: tuple[float, float, float, float]  # command RMS about its mean, u1..u4
    saturated_fraction: float        # share of the flight's airborne samples saturated
    min_height_m: float | None

    def to_dict(self) -> dict[str, object]:
        return {"flight": self.flight, "t_start_s": round(self.t_start_s, 4),
                "t_end_s": round(self.t_end_s, 4), "n_samples": self.n_samples,
                "excitation_rms": [float(f"{x:.6g}") for x in self.excitation_rms],
                "saturated_fraction": float(f"{self.saturated_fraction:.4g}"),
                "min_height_m": None if self.min_height_m is None
                else float(f"{self.min_height_m:.4g}")}


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges [start, stop) of the True runs of a boolean array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.nonzero(d == 1)[0]
    stops = np.nonzero(d == -1)[0]
    return list(zip(starts.tolist(), stops.tolist()))


def _dilate(mask: np.ndarray, k: int) -> np.ndarray:
    if k <= 0 or not mask.any():
        return mask
    c = np.convolve(mask.astype(float), np.ones(2 * k + 1), mode="same")
    return c > 0.5


def saturation_mask(data: ChannelData, margin: float) -> np.ndarray:
    """Samples where some rotor command sits at its limit (declared or observed plateau)."""
    thr = data.thrust_cmd_n
    if not np.isfinite(thr).any():
        return np.zeros(data.n, bool)
    thr = np.where(np.isfinite(thr), thr, 0.0)
    if data.thrust_max_n:
        hi = data.thrust_max_n * (1.0 - margin)
        sat = (thr >= hi).any(axis=1)
    else:
        top = thr.max()
        at_top = np.isclose(thr, top, rtol=1e-9, atol=1e-12).any(axis=1)
        sat = at_top if at_top.mean() > 0.005 else np.zeros(data.n, bool)
    # a rotor commanded to (near) zero thrust while the others fly is at its lower limit
    total = thr.sum(axis=1)
    lo = (thr <= margin * np.maximum(total / 4.0, 1e-9)[:, None]).any(axis=1) & (total > 0)
    return sat | lo


def applied_mask(data: ChannelData, sat: np.ndarray) -> np.ndarray:
    """Samples whose logged u1..u4 are what their logged rotor commands apply (N,) bool.

    The map ``u = f M`` (4 x 4, the allocation) is learned by least squares on the armed,
    unsaturated samples, where a mixer passes the demand through unchanged. When it holds
    there exactly (to 1e-5 of each input's RMS: float32 logs pass), a saturated sample whose
    logged u still satisfies it records the mixer's *output* -- what was applied -- and is
    marked True; a log of the controller's demand (PX4's ``vehicle_torque_setpoint``) fails
    the test on its saturated samples. Unsaturated known samples are always True; without
    rotor commands (or when the map is not exact) only they are.
    """
    u, thr = data.u_cmd, data.thrust_cmd_n
    known = np.isfinite(thr).all(axis=1) & np.isfinite(u).all(axis=1)
    if data.u_known is not None:
        known &= data.u_known
    free = ~sat & known & data.armed & (np.where(known[:, None], thr, 0.0).sum(axis=1) > 0)
    out = ~sat
    if free.sum() < 50 or not (sat & known).any():
        return out
    F, U = thr[free], u[free]
    P, _, rank, _ = np.linalg.lstsq(F, U, rcond=None)
    tol = 1e-5 * np.sqrt(np.mean(U ** 2, axis=0)) + 1e-9
    if rank < 4 or np.any(np.abs(U - F @ P) > tol):
        return out
    cand = sat & known
    ok = np.zeros(data.n, bool)
    ok[cand] = np.all(np.abs(u[cand] - thr[cand] @ P) <= tol, axis=1)
    return out | ok


def airborne_mask(data: ChannelData, config: IdentificationConfig) -> np.ndarray:
    """Armed and off the ground (by height if known, else by thrust)."""
    armed = data.armed.copy()
    z = data.z_m
    if np.isfinite(z).mean() > 0.5:
        zz = np.where(np.isfinite(z), z, -np.inf)
        return armed & (zz > LANDED_HEIGHT_M + config.min_airborne_height_m)
    u4 = data.u_cmd[:, 3]
    if not np.any(u4 > 0):
        return np.zeros(data.n, bool)
    level = np.percentile(u4[u4 > 0], 75)
    return armed & (u4 > 0.5 * level)


def select_segments(data: ChannelData, config: IdentificationConfig,
                    edge_s: float = 0.3) -> tuple[np.ndarray, list[Segment]]:
    """Usable samples of one flight and the segments they form.

    Returns
    -------
    mask : ndarray of bool, shape (N,)
        Samples used.
    segments : list of Segment
    """
    fs = 1.0 / data.dt_s
    sat_raw = saturation_mask(data, config.saturation_margin)
    # a saturated sample whose logged u is what was applied stays (the plant is linear in it)
    drop = (sat_raw & ~applied_mask(data, sat_raw) if config.saturated_samples == "applied"
            else sat_raw)
    sat = _dilate(drop, int(round(0.2 * fs)))
    usable = airborne_mask(data, config) & ~sat
    usable &= np.isfinite(data.rates_rad_s).all(axis=1) & np.isfinite(data.u_cmd).all(axis=1)
    if data.u_known is not None:  # commands NaN in the log (zero-filled for the filters)
        usable &= data.u_known
    edge = int(round(edge_s * fs))
    min_n = int(round(config.min_segment_s * fs))
    mask = np.zeros(data.n, bool)
    segments: list[Segment] = []
    air = airborne_mask(data, config)
    # share of the flight's airborne samples with a rotor command at its limit (the usable
    # runs themselves exclude them, so this is reported per flight, on each of its segments)
    sat_share = float(sat_raw[air].mean()) if air.any() else 0.0
    for a, b in runs(usable):
        a2, b2 = a + edge, b - edge
        if b2 - a2 < min_n:
            continue
        mask[a2:b2] = True
        u = data.u_cmd[a2:b2]
        exc = tuple(float(np.std(u[:, j])) for j in range(4))
        zseg = data.z_m[a2:b2]
        segments.append(Segment(
            flight=data.name, t_start_s=float(data.t_s[a2]), t_end_s=float(data.t_s[b2 - 1]),
            n_samples=int(b2 - a2), excitation_rms=exc,  # type: ignore[arg-type]
            saturated_fraction=sat_share,
            min_height_m=float(np.nanmin(zseg)) if np.isfinite(zseg).any() else None))
    return mask, segments
