"""Which compiled kernels a run of the pipeline needs, compiled ahead on a free core."""

from __future__ import annotations

__all__ = ["compile_ahead_for"]


def compile_ahead_for(*, ekf: bool = True, smooth: bool = True, replay: bool = True) -> list[str]:
    """Start compiling (``jit.compile_ahead``, a child process) kernels a run with these stages
    calls: the EKF's measurement model, its RTS backward pass, the replay's plant and its loop's
    kernels (``replay.replay_kernels``). The rest
    of the forward pass (and the log reader's scanner) this process compiles meanwhile: it
    needs them first. Returns the kernels the child compiles (empty: all in the cache)."""
    from taqs.jit import compile_ahead

    ekf_k, plant_k = [], []
    if ekf:
        from taqs.estimation import ekf_kernels

        ekf_k = ekf_kernels(forward=False, smooth=smooth)
    if replay:
        from taqs.replay import replay_kernels
        from taqs.sim import plant_kernels

        plant_k = plant_kernels() + replay_kernels()
    # the measurement model first (the forward pass calls it soonest), then the plant; the
    # backward pass last: by then this process has cached the building blocks both passes share
    kernels = ekf_k[:1] + plant_k + ekf_k[1:]
    return compile_ahead(kernels)
