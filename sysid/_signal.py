"""``scipy.signal``'s filters as identification uses them, without importing ``scipy.signal``.

``import scipy.signal`` costs about 0.5 s CPU on top of ``scipy.optimize`` (its package
imports ``scipy.stats``, for peak finding): the larger part of what ``identify-params`` loaded
in a background thread while its EKF ran, holding the GIL the EKF's own Python then waited for.
The results here are ``scipy.signal``'s bit for bit, by construction:

* :func:`lfilter_fir` (the refined-IV whitening, ``a == [1.0]``): scipy's own NumPy branch of
  ``lfilter`` for a one-coefficient denominator (``b / a[0]``, ``np.convolve``, truncated).
* :func:`lfilter_iir` (the actuator's first-order lag, with ``zi``): the compiled routine
  ``lfilter`` calls (``scipy.signal._sigtools._linear_filter``).
* :func:`butter_sos` and :func:`sosfiltfilt` (the zero-phase Butterworth low-pass): the
  sections and their steady-state initial delays (``butter``, ``sosfilt_zi``) of the corners
  the identification uses at common sample rates, from :data:`_BUTTER` (each entry compared
  with scipy's by ``tests/test_sysid_numerics.py``), and ``sosfiltfilt``'s padding and two
  passes written out around the compiled ``scipy.signal._sosfilt._sosfilt``.

The compiled routines are loaded from their extension files without running
``scipy/signal/__init__.py``. Anything else (another corner, another scipy layout without those
files) goes to ``scipy.signal`` itself: the same numbers, only the import cost returns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["butter_sos", "lfilter_fir", "lfilter_iir", "sosfiltfilt"]

#: compiled routines by extension name -> callable (False: not loadable, use scipy.signal)
_compiled: dict[str, Any] = {}

#: (normalised corner wn, order) -> (``butter(order, wn, output="sos")``,
#: ``sosfilt_zi`` of it), scipy 1.17: the identification's 15 Hz (order 2) and 8 Hz (order 4)
#: corners (``min(cutoff, 0.45 fs)``, rounded to 12 digits as ``_filters.lowpass_sos`` does)
_BUTTER: dict[tuple[float, int], tuple[list[list[float]], list[list[float]]]] = {
    (0.6, 2): (  # 50 Hz
        [[0.39133577250176854, 0.7826715450035371, 0.39133577250176854, 1.0,
          0.3695273773512411, 0.19581571265583297]],
        [[0.6086642274982315, 0.19552005984593557]]),
    (0.32, 4): (  # 50 Hz
        [[0.02287020771629096, 0.04574041543258192, 0.02287020771629096, 1.0,
          -0.602033202257445, 0.12355934398734861],
         [1.0, 2.0, 1.0, 1.0, -0.8099502989391327, 0.5115897646941701]],
        [[0.15253965872246836, 0.0011966796902094226],
         [0.8245901335612406, -0.33617989825541067]]),
    (0.3, 2): (  # 100 Hz
        [[0.13110643991662593, 0.26221287983325187, 0.13110643991662593, 1.0,
          -0.7477891782585034, 0.27221493792500717]],
        [[0.868893560083374, -0.14110849800838124]]),
    (0.16, 4): (  # 100 Hz
        [[0.002234891698082326, 0.004469783396164652, 0.002234891698082326, 1.0,
          -1.2128120926202186, 0.3840041622865537],
         [1.0, 2.0, 1.0, 1.0, -1.479798894397217, 0.6886769530538618]],
        [[0.04998462296607895, -0.01781761928553933],
         [0.9477804853358396, -0.6364574383897011]]),
    (0.15, 2): (  # 200 Hz
        [[0.04125353724172031, 0.08250707448344062, 0.04125353724172031, 1.0,
          -1.3489677452527948, 0.5139818942196759]],
        [[0.9587464627582809, -0.4727283569779562]]),
    (0.08, 4): (  # 200 Hz
        [[0.0001832160233696094, 0.0003664320467392188, 0.0001832160233696094, 1.0,
          -1.5752399777881516, 0.6263342591591414],
         [1.0, 2.0, 1.0, 1.0, -1.7688278599237215, 0.8262013329476159]],
        [[0.014160152232603977, -0.008800526907082353],
         [0.9856566317440246, -0.8118579646916407]]),
    (0.12, 2): (  # 250 Hz
        [[0.02785976611713602, 0.05571953223427204, 0.02785976611713602, 1.0,
          -1.475480443592646, 0.5869195080611902]],
        [[0.9721402338828631, -0.5590597419440537]]),
    (0.064, 4): (  # 250 Hz
        [[7.957016345212992e-05, 0.00015914032690425984, 7.957016345212992e-05, 1.0,
          -1.6544507637455192, 0.6884647986656827],
         [1.0, 2.0, 1.0, 1.0, -1.8205716411956112, 0.8580009734763099]],
        [[0.0092777629067225, -0.0063626242647533806],
         [0.9906426669298208, -0.8486436404061313]]),
    (0.06, 2): (  # 500 Hz
        [[0.007820208033497193, 0.015640416066994386, 0.007820208033497193, 1.0,
          -1.734725768809275, 0.7660066009432638]],
        [[0.992179791966502, -0.758186392909766]]),
    (0.032, 4): (  # 500 Hz
        [[5.6165622863812905e-06, 1.1233124572762581e-05, 5.6165622863812905e-06, 1.0,
          -1.8210503582611859, 0.8302914688064609],
         [1.0, 2.0, 1.0, 1.0, -1.9163030327246362, 0.9260275129309734]],
        [[0.0024255034892979475, -0.00201292167618841],
         [0.9975688799484072, -0.9235963928793812]]),
}


def _load(name: str, attr: str) -> Any:
    """``scipy.signal.<name>.<attr>`` from the extension file, without ``scipy.signal``'s
    package import; False when it cannot be loaded that way."""
    if name in _compiled:
        return _compiled[name]
    import importlib.machinery
    import importlib.util
    import os
    import sys

    import scipy

    found: Any = False
    module = sys.modules.get(f"scipy.signal.{name}")   # scipy.signal imported already
    try:
        if module is None:
            folder = os.path.join(os.path.dirname(scipy.__file__), "signal")
            for suffix in importlib.machinery.EXTENSION_SUFFIXES:
                path = os.path.join(folder, name + suffix)
                spec = importlib.util.spec_from_file_location(f"scipy.signal.{name}", path)
                if os.path.isfile(path) and spec is not None and spec.loader is not None:
                    module = importlib.util.module_from_spec(spec)
                    spec.loader.exec_module(module)
                    break
        found = getattr(module, attr, False) if module is not None else False
    except (ImportError, OSError, AttributeError):
        found = False
    _compiled[name] = found
    return found


def lfilter_iir(b: Any, a: Any, x: np.ndarray, axis: int, zi: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.lfilter(b, a, x, axis=axis, zi=zi)`` for ``len(a) > 1``: ``(y, zf)``.

    ``x`` float64 (time on ``axis``), ``zi`` the initial delays (``lfilter``'s shape)."""
    b, a = np.atleast_1d(b), np.atleast_1d(a)
    if len(a) < 2:
        raise ValueError("lfilter_iir needs a denominator of two or more coefficients")
    linear_filter = _load("_sigtools", "_linear_filter")
    if linear_filter is False:
        from scipy.signal import lfilter

        return lfilter(b, a, x, axis=axis, zi=zi)
    y, zf = linear_filter(b, a, np.asarray(x), axis, np.asarray(zi))
    return y, zf


def lfilter_fir(b: Any, x: np.ndarray, axis: int = 0) -> np.ndarray:
    """``scipy.signal.lfilter(b, [1.0], x, axis=axis)``: the FIR filter ``b`` along ``axis``
    of ``x`` (float64), zero initial state; the same shape as ``x``."""
    bb = np.array(np.atleast_1d(b), dtype=np.float64)
    bb /= np.float64(1.0)   # scipy's ``b /= a[0]`` (exact): kept to the letter
    xx = np.asarray(x, dtype=np.float64)
    out_full = np.apply_along_axis(lambda y: np.convolve(bb, y), axis, xx)
    ind = [slice(None)] * out_full.ndim
    ind[axis] = slice(out_full.shape[axis] - len(bb) + 1)
    return out_full[tuple(ind)]


def butter_sos(order: int, wn: float) -> np.ndarray:
    """``scipy.signal.butter(order, wn, btype="low", output="sos")`` (n_sections, 6)."""
    entry = _BUTTER.get((wn, order))
    if entry is not None:
        return np.array(entry[0], dtype=np.float64)
    from scipy.signal import butter

    return butter(order, wn, btype="low", output="sos")


def _sosfilt0(sosfilt: Any, sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """``scipy.signal.sosfilt(sos, x, axis=0, zi=zi)[0]`` for float64 ``x`` and ``zi``."""
    n_sections = sos.shape[0]
    zi = np.array(zi, dtype=np.float64)               # a copy: filtered in place
    x = np.moveaxis(x, 0, -1)
    zi = np.moveaxis(zi, (0, 1), (-2, -1))
    x_shape = x.shape
    x = np.reshape(x, (-1, x.shape[-1]))
    x = np.array(x, np.float64, order="C")            # a copy: filtered in place
    zi = np.ascontiguousarray(np.reshape(zi, (-1, n_sections, 2)))
    sosfilt(sos.astype(np.float64, copy=False), x, zi)
    return np.moveaxis(x.reshape(x_shape), -1, 0)


def sosfiltfilt(sos: np.ndarray, x: np.ndarray, padlen: int) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x, axis=0, padlen=padlen)`` (odd padding) for float64
    ``x`` (time on axis 0) and sections ``sos`` from :func:`butter_sos`."""
    sos = np.asarray(sos)
    x = np.asarray(x)
    key = next((k for k, (s, _) in _BUTTER.items() if np.array_equal(sos, s)), None)
    sosfilt = _load("_sosfilt", "_sosfilt")
    if (key is None or sosfilt is False or x.dtype != np.float64 or x.ndim < 1
            or not 0 < padlen < x.shape[0] - 1):
        from scipy.signal import sosfiltfilt as scipy_sosfiltfilt

        return scipy_sosfiltfilt(sos, x, axis=0, padlen=padlen)
    n_sections = sos.shape[0]
    zi = np.array(_BUTTER[key][1], dtype=np.float64).reshape([n_sections, 2] + [1] * (x.ndim - 1))
    n = padlen                                          # odd_ext(x, padlen, axis=0)
    ext = np.concatenate((2 * x[0:1] - x[n:0:-1], x, 2 * x[-1:] - x[-2:-(n + 2):-1]), axis=0)
    y = _sosfilt0(sosfilt, sos, ext, zi * ext[0:1])
    y = _sosfilt0(sosfilt, sos, y[::-1], zi * y[-1:])
    return y[::-1][n:-n]
