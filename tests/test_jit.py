"""``taqs.jit.compile_ahead``: a child compiles kernels into numba's cache; this process loads them.

Each check runs in a fresh interpreter with its own empty ``NUMBA_CACHE_DIR`` (numba reads it
once, at import), on a tiny kernel (well under a second to compile).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

_KERNEL = '''
from numba import njit

@njit(cache=True)
def twice(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += 2.0 * x[i]
    return s
'''

_SCRIPT = '''
import os, sys
import numpy as np
from numba import types as nt
sys.path.insert(0, sys.argv[1])
import kmod
import taqs.jit as jit
from taqs.jit import Kernel, cached, compile_ahead, pending

if os.environ.get("FAKE_BUSY"):                 # auto on a busy machine: the child declines
    jit._core_free = lambda probe_s=0.0: False
k = Kernel("kmod.twice", kmod.twice, (nt.Array(nt.float64, 1, "C"),))
print("cached", cached([k]))
started = compile_ahead([k])
print("started", started)
pid = os.fork()                      # a worker forked meanwhile: waits for the child first
if pid == 0:
    ok = pending() == [] and kmod.twice(np.ones(3)) == 6.0
    os._exit(0 if ok and kmod.twice.stats.cache_misses == {} else 3)
_, status = os.waitpid(pid, 0)
print("fork", os.waitstatus_to_exitcode(status))
print("value", kmod.twice(np.arange(4.0)))
print("misses", sum(kmod.twice.stats.cache_misses.values()))
print("hits", sum(kmod.twice.stats.cache_hits.values()))
print("pending", pending())
print("again", compile_ahead([k]))
'''


def _run(tmp_path: Path, **env: str) -> dict[str, str]:
    (tmp_path / "kmod.py").write_text(_KERNEL)
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent(_SCRIPT))
    e = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "TAQS_COMPILE"))}
    e.update(NUMBA_CACHE_DIR=str(tmp_path / "cache"), **env)
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                       text=True, env=e, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    return dict(line.split(" ", 1) for line in r.stdout.strip().splitlines())


@pytest.mark.skipif(not hasattr(os, "fork") or len(os.sched_getaffinity(0)) < 2,
                    reason="compiling ahead needs fork and a second core")
def test_child_compiles_and_this_process_loads_from_the_cache(tmp_path: Path) -> None:
    out = _run(tmp_path, TAQS_COMPILE_AHEAD="1")   # whatever the machine's load
    assert out["started"] == "['kmod.twice']"
    assert out["fork"] == "0"            # the forked worker found it cached, compiled nothing
    assert out["value"] == "12.0"
    assert out["misses"] == "0" and out["hits"] == "1"   # loaded, never compiled here
    assert out["pending"] == "[]"
    assert out["again"] == "[]"          # compiled now: no second child


@pytest.mark.skipif(not hasattr(os, "fork") or len(os.sched_getaffinity(0)) < 2,
                    reason="compiling ahead needs fork and a second core")
def test_auto_on_a_busy_machine_leaves_the_compiling_to_this_process(tmp_path: Path) -> None:
    out = _run(tmp_path, FAKE_BUSY="1")            # TAQS_COMPILE_AHEAD unset: auto
    assert out["cached"] == "False"
    assert out["started"] == "['kmod.twice']"     # handed to the child, which declined
    assert out["fork"] == "3"                       # so the forked worker compiled it itself
    assert out["value"] == "12.0" and out["pending"] == "[]"
    again = _run(tmp_path, FAKE_BUSY="1")           # a new process: numba's cache index has it
    assert again["cached"] == "True" and again["started"] == "[]"


def test_core_free_judges_the_idle_time_now(monkeypatch: pytest.MonkeyPatch) -> None:
    """Idle ticks over the probe, times the CPUs: most of a core idle compiles ahead."""
    import taqs.jit as jit

    monkeypatch.setattr(jit.time, "sleep", lambda s: None)
    monkeypatch.setattr(jit.os, "cpu_count", lambda: 2)
    for idle, want in [(50, True), (40, True), (30, False), (0, False)]:   # of 100 ticks
        ticks = iter([(1000, 5000), (1000 + idle, 5100)])
        monkeypatch.setattr(jit, "_idle_ticks", lambda t=ticks: next(t))
        assert jit._core_free() is want, idle


def test_off_switch_compiles_in_process(tmp_path: Path) -> None:
    out = _run(tmp_path, TAQS_COMPILE_AHEAD="0")
    assert out["started"] == "[]"
    assert out["fork"] == "3"            # the forked worker had to compile it itself
    assert out["value"] == "12.0"


def test_ekf_kernels_are_the_signatures_a_run_compiles() -> None:
    """The signatures ``estimation.ekf_kernels`` compiles ahead are the ones ``run_ekf`` calls:
    a wrong one would compile a kernel twice (once ahead, uselessly; once on the call)."""
    from taqs.estimation import ekf_kernels, run_ekf
    from taqs.flightlog import read_flight

    root = Path(__file__).resolve().parent.parent
    flight = read_flight(root / "data" / "samples" / "hover_robust.mcap")
    run_ekf(flight, smooth=True)
    for k in ekf_kernels():
        # the measurement model is compiled inside the forward pass: on a warm cache the
        # forward pass is loaded whole and the model never is
        allowed = ([k.signature], []) if k.name == "estimation.measurement" else ([k.signature],)
        assert k.dispatcher.signatures in allowed, (k.name, k.dispatcher.signatures)
    names = [k.name for k in ekf_kernels()]
    assert names == ["estimation.measurement", "estimation.forward_pass",
                     "estimation.backward_pass"]


_KERNELS2 = '''
from numba import njit

@njit(cache=True)
def slow(x):
    return x.sum() + 1.0

@njit(cache=True)
def fast(x):
    return x.sum() + 2.0
'''

_STEAL = '''
import os, sys, time
import numpy as np
from numba import types as nt
sys.path.insert(0, sys.argv[1])
import kmod2
from taqs.jit import Kernel, compile_ahead, pending


class Slow:
    """The dispatcher, but its compile (in the child) first sleeps: the child is busy."""

    def __init__(self, d):
        self.d = d

    def __getattr__(self, name):
        return getattr(self.d, name)

    def compile(self, sig):
        time.sleep(3.0)
        return self.d.compile(sig)


f1 = (nt.Array(nt.float64, 1, "C"),)
ks = [Kernel("kmod2.slow", Slow(kmod2.slow), f1), Kernel("kmod2.fast", kmod2.fast, f1)]
print("started", compile_ahead(ks))
print("fast", kmod2.fast(np.ones(3)))               # the child has not started it: compiled here
print("fast_misses", sum(kmod2.fast.stats.cache_misses.values()))
print("pending", pending())
pid = os.fork()                                      # waits for the child's slow kernel
if pid == 0:
    os._exit(0 if kmod2.slow.stats.cache_misses == {} and kmod2.slow(np.ones(2)) == 3.0 else 3)
_, status = os.waitpid(pid, 0)
print("fork", os.waitstatus_to_exitcode(status))
print("pending_after", pending())
'''


@pytest.mark.skipif(not hasattr(os, "fork") or len(os.sched_getaffinity(0)) < 2,
                    reason="compiling ahead needs fork and a second core")
def test_a_kernel_the_child_has_not_started_is_compiled_here(tmp_path: Path) -> None:
    """This process does not idle behind the child's queue: the child is busy with ``slow``
    when ``fast`` is first called here, so ``fast`` compiles here and the child skips it."""
    (tmp_path / "kmod2.py").write_text(_KERNELS2)
    script = tmp_path / "steal.py"
    script.write_text(textwrap.dedent(_STEAL))
    log = tmp_path / "ahead.log"
    e = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "TAQS_COMPILE"))}
    e.update(NUMBA_CACHE_DIR=str(tmp_path / "cache"), TAQS_COMPILE_AHEAD="1",
             TAQS_COMPILE_AHEAD_LOG=str(log))
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                       text=True, env=e, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    out = dict(line.split(" ", 1) for line in r.stdout.strip().splitlines())
    assert out["started"] == "['kmod2.slow', 'kmod2.fast']"
    # compiled here (waiting would have found it in the cache, compiled by the child)
    assert out["fast"] == "5.0" and out["fast_misses"] == "1"
    assert out["pending"] == "['kmod2.slow']"
    assert out["fork"] == "0"                     # the worker found slow in the cache
    assert out["pending_after"] == "[]"
    assert [line.split()[0] for line in log.read_text().splitlines()] == ["kmod2.slow"]


_LIGHT = '''
import sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from numba import njit
import taqs.jit as jit
from numba.core import caching
full = caching.Cache.load_overload
import kmod
with jit.light_cache_loads():
    value = kmod.twice(np.arange(4.0))          # run 2: loaded from the cache
    light = "numba.np.arraymath" not in sys.modules

    @njit
    def fresh(x):                               # a compile inside: numba refreshes itself
        return np.sum(x) + np.empty(2).size
    compiled = fresh(np.ones(3))
print("value", value, "compiled", compiled)
print("misses", sum(kmod.twice.stats.cache_misses.values()),
      "hits", sum(kmod.twice.stats.cache_hits.values()))
print("light", light, "restored", caching.Cache.load_overload is full)
'''


def test_light_cache_loads_skip_the_registries_not_the_kernel(tmp_path: Path) -> None:
    """``jit.light_cache_loads``: a cached kernel loads (a cache hit, the same value) without
    numba's compile-time registries (``numba.np.arraymath`` never imported); a kernel compiled
    within still compiles (numba's compiler refreshes its contexts itself); numba's own
    method is back afterwards."""
    (tmp_path / "kmod.py").write_text(_KERNEL)
    script = tmp_path / "light.py"
    script.write_text(textwrap.dedent(_LIGHT))
    e = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "TAQS_COMPILE"))}
    e.update(NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    fill = "import sys; sys.path.insert(0, sys.argv[1]); import numpy, kmod; kmod.twice(numpy.ones(2))"
    subprocess.run([sys.executable, "-c", fill, str(tmp_path)], env=e, timeout=120, check=True)
    r = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                       text=True, env=e, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0] == "value 12.0 compiled 5.0"
    assert lines[1] == "misses 0 hits 1"
    assert lines[2] == "light True restored True"
