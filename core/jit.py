"""Compile ahead: the numba kernels a command will need, compiled by a child process meanwhile.

numba compiles a kernel on its first call, holding the GIL, so on a first run (an empty cache)
one core compiles kernel after kernel while the others idle. :func:`compile_ahead` takes the
kernels a command will call later (each with the one signature it calls it with), loads those
already in numba's on-disk cache (what the first call would do anyway) and forks **one** child
that compiles the others, in the order given, into that cache while this process goes on with
its own work. The first call of such a kernel here waits until the child has written it, then
numba loads it from the cache: each kernel is compiled once, on the other core. A kernel this
process needs before the child has started it is compiled here instead (the child is told to
skip it): this process never idles behind the child's queue. Every fork of this process (a
Monte Carlo pool) first waits for the child, so no worker compiles a kernel.

The CPU time does not drop, it grows (the small building blocks both processes inline are
compiled twice); the wall time drops only where a core is free. So by default (``auto``) the
child first watches the machine for :data:`PROBE_S` (sleeping: this process goes on) and
compiles only if most of a core stayed idle meanwhile (``/proc/stat``; elsewhere: the 1-minute
load average below the usable cores minus one); otherwise it exits at once and this process
compiles on first call as usual. The 1-minute load average alone was the wrong judge on a
fresh machine: a ``pip install`` just before leaves it near 1 for a minute on an idle 2-core
machine. With one usable core, without ``os.fork`` (Windows) or with
``TAQS_COMPILE_AHEAD=0`` it does nothing; ``TAQS_COMPILE_AHEAD=1`` compiles regardless of
the load.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import select
import signal
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["ENV_COMPILE_AHEAD", "ENV_LOG", "Kernel", "cached", "compile_ahead", "light_cache_loads",
           "pending"]

#: ``TAQS_COMPILE_AHEAD``: ``0`` no child process (numba compiles each kernel on its first
#: call); ``1`` a child whenever fork and two usable cores exist; unset (``auto``): the child
#: compiles only if a core is free now (:func:`_core_free`): on a busy machine it would only
#: compete with this process and add its own CPU time
ENV_COMPILE_AHEAD = "TAQS_COMPILE_AHEAD"
#: ``TAQS_COMPILE_AHEAD_LOG=FILE``: the child appends each kernel's compile CPU time to FILE
ENV_LOG = "TAQS_COMPILE_AHEAD_LOG"
#: seconds the child (``auto``) watches the machine's idle time before it decides
PROBE_S = 0.25
#: idle cores (averaged over :data:`PROBE_S`) the child needs to compile: most of one
FREE_CORES = 0.75


@dataclass(frozen=True)
class Kernel:
    """A compiled kernel (a ``numba.njit(cache=True)`` dispatcher) and the argument types
    (numba types) a command calls it with."""

    name: str
    dispatcher: Any
    signature: tuple[Any, ...]


class _Child:
    """The compiling child: its pid, the read end of its report pipe and the write end of its
    skip pipe, the kernels it still owes and those of them it has started."""

    def __init__(self, pid: int, fd: int, skip_fd: int, owed: dict[str, Kernel]) -> None:
        self.pid, self.fd, self.skip_fd, self.owed = pid, fd, skip_fd, owed
        self.started: set[str] = set()
        self.buf = b""


_child: _Child | None = None
_hooks_installed = False


def pending() -> list[str]:
    """Names of the kernels the child has not reported compiled yet (empty: none running)."""
    return sorted(_child.owed) if _child is not None else []


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _idle_ticks() -> tuple[int, int] | None:
    """(idle, total) clock ticks of all CPUs since boot (``/proc/stat``), None elsewhere."""
    try:
        with open("/proc/stat", "rb") as f:
            fields = [int(v) for v in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    if len(fields) < 5:
        return None
    return fields[3] + fields[4], sum(fields)   # idle + iowait; user .. steal


def _core_free(probe_s: float = PROBE_S) -> bool:
    """Most of a core idle now: measured over ``probe_s`` seconds (this process sleeps) from
    ``/proc/stat``; where that does not exist, the 1-minute load average below the usable
    cores minus one."""
    a = _idle_ticks()
    if a is not None:
        time.sleep(probe_s)
        b = _idle_ticks()
        if b is not None and b[1] > a[1]:
            return (b[0] - a[0]) / (b[1] - a[1]) * (os.cpu_count() or 1) >= FREE_CORES
    try:
        return os.getloadavg()[0] < _usable_cpus() - 1
    except OSError:
        return False


@contextlib.contextmanager
def light_cache_loads() -> Iterator[None]:
    """Within: numba loads a kernel from its on-disk cache without first loading every
    registry of its target. numba's ``Cache.load_overload`` calls ``target_context.refresh()``
    before each load: on the first, about 0.2 s CPU of imports (``numba.np.arraymath``,
    ``linalg`` and through it all of ``scipy.linalg``, typed containers, random generators)
    that only *compiling* a kernel uses, and numba's compiler refreshes both contexts itself
    (``CompilerBase``; lowering refreshes on a missing implementation). Here a load initialises
    only the runtime (NRT: the allocations of the loaded code), as that refresh would. The same
    machine code is loaded and run: no number changes. Restored on exit; with another numba
    (no such method), nothing changes."""
    try:
        from numba.core import caching
        from numba.core.runtime import rtsys
    except ImportError:    # pragma: no cover - numba without these modules
        yield
        return
    full = caching.Cache.__dict__.get("load_overload")
    if full is None or not hasattr(caching.Cache, "_load_overload"):
        yield
        return

    def load_overload(self: Any, sig: Any, target_context: Any) -> Any:
        rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)
        return None   # pragma: no cover - the guard swallowed an I/O error, as numba's

    caching.Cache.load_overload = load_overload  # type: ignore[method-assign]
    try:
        yield
    finally:
        caching.Cache.load_overload = full  # type: ignore[method-assign]


def _load_cached(k: Kernel) -> bool:
    """``k`` ready in this process: compiled already, or loaded from numba's cache (as numba's
    ``Dispatcher.compile`` does before compiling). False if it would have to be compiled."""
    disp = k.dispatcher
    if tuple(k.signature) in disp.overloads:
        return True
    from numba.core.compiler_lock import global_compiler_lock

    try:
        with global_compiler_lock:
            cres = disp._cache.load_overload(k.signature, disp.targetctx)
            if cres is None:
                return False
            if not cres.objectmode:
                disp.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
            disp.add_overload(cres)
            return True
    except Exception:   # an unexpected numba: let the first call compile it, as usual
        return False


def cached(kernels: Sequence[Kernel]) -> bool:
    """True if none of ``kernels`` needs compiling: each is compiled in this process already
    or listed in numba's on-disk cache index (its first call loads it). Reads only the index:
    numba's own start-up (about 0.5 s CPU: its typing registries, scipy.linalg for BLAS) is
    not paid here. A caller with a cheaper way than compiling (a small input) takes it when
    this is False."""
    for k in kernels:
        disp, sig = k.dispatcher, tuple(k.signature)
        try:   # numba's private cache API, as _load_cached; anything unexpected: not cached
            if sig in disp.overloads:
                continue
            index = disp._cache._cache_file._load_index()
        except Exception:   # no cache (NullCache), NUMBA_DISABLE_JIT (a plain function), ...
            return False
        if not any(isinstance(key, tuple) and key and key[0] == sig for key in index):
            return False
    return True


def compile_ahead(kernels: Sequence[Kernel]) -> list[str]:
    """Start the child compiling those of ``kernels`` not in numba's cache; returns their names
    (empty: all cached, or compiling ahead is off or impossible here; with ``auto`` the child
    may still leave them to this process, see the module's docstring). At most one child
    runs: while one does, further calls do nothing."""
    global _child
    mode = os.environ.get(ENV_COMPILE_AHEAD, "auto")
    if _child is not None or mode == "0" or not hasattr(os, "fork") or _usable_cpus() < 2:
        return []
    owed = {k.name: k for k in kernels if not _load_cached(k)}
    if not owed:
        return []
    _install_hooks()
    r, w = os.pipe()                              # child -> this process: started / done
    skip_r, skip_w = os.pipe()                    # this process -> child: compiled here
    pid = os.fork()
    if pid == 0:                                  # the child: compile, report, leave
        os.close(r)
        os.close(skip_w)
        if mode != "1" and not _core_free():      # no core to spare: this process compiles
            os._exit(0)
        _compile_and_exit(list(owed.values()), w, skip_r)
    os.close(w)
    os.close(skip_r)
    os.set_blocking(r, False)
    _child = _Child(pid, r, skip_w, owed)
    for k in owed.values():
        _hook(k)
    return list(owed)


def _compile_and_exit(kernels: list[Kernel], fd: int, skip_fd: int) -> None:
    """The child's work: each kernel in turn, unless this process has taken it meanwhile;
    reports ``+name`` when it starts one and ``name`` when it is in the cache."""
    code = 0
    log = os.environ.get(ENV_LOG)
    os.set_blocking(skip_fd, False)
    skipped: set[str] = set()
    try:
        for k in kernels:
            skipped |= set(_read_lines(skip_fd)[0])
            if k.name in skipped:
                continue
            os.write(fd, b"+" + k.name.encode() + b"\n")
            t0 = time.process_time()
            k.dispatcher.compile(k.signature)     # writes numba's cache (cache=True)
            if log:   # before the report: once it has all it needs, the parent stops us
                with open(log, "a", encoding="utf-8") as f:
                    f.write(f"{k.name} {time.process_time() - t0:.3f} s CPU\n")
            os.write(fd, k.name.encode() + b"\n")
    except BaseException:  # noqa: BLE001 - the parent compiles what is missing, as usual
        code = 1
    finally:
        os._exit(code)   # no atexit, no buffered output of the parent flushed twice


def _read_lines(fd: int, buf: bytes = b"", block: bool = False) -> tuple[list[str], bytes, bool]:
    """Whole lines readable from ``fd`` now (``block``: wait for at least one read), the
    unfinished rest, and whether the writer has closed its end."""
    lines: list[str] = []
    while True:
        if block:
            select.select([fd], [], [])
        try:
            chunk = os.read(fd, 4096)
        except BlockingIOError:
            return lines, buf, False
        if not chunk:
            return lines, buf, True
        buf += chunk
        *done, buf = buf.split(b"\n")
        lines += [d.decode() for d in done]
        block = False


def _hook(k: Kernel) -> None:
    """``k``'s first compile here waits for the child, then numba finds it in the cache."""
    disp = k.dispatcher

    def compile(sig: Any) -> Any:
        _wait_for(k.name)
        disp.__dict__.pop("compile", None)
        return disp.compile(sig)

    disp.compile = compile


def _unhook_all(kernels: Sequence[Kernel]) -> None:
    for k in kernels:
        k.dispatcher.__dict__.pop("compile", None)


def _drain(c: _Child, block: bool = False) -> bool:
    """Take in the child's reports (``block``: wait for one); False once it has exited."""
    lines, c.buf, closed = _read_lines(c.fd, c.buf, block)
    for line in lines:
        if line.startswith("+"):
            c.started.add(line[1:])
        else:
            c.owed.pop(line, None)
    return not closed


def _wait_for(name: str | None) -> None:
    """Block until the child has reported ``name`` (None: everything) or has exited. A kernel
    the child has not started yet is compiled here instead (the child is told to skip it):
    this process never idles behind the child's queue."""
    c = _child
    if c is None:
        return
    alive = _drain(c)
    if alive and name is not None and name in c.owed and name not in c.started:
        c.owed.pop(name)                # the hook compiles it here, as numba would
        try:
            os.write(c.skip_fd, name.encode() + b"\n")
        except OSError:   # the child has just exited
            pass
        if not c.owed:
            _finish()
        return
    while alive and c.owed and (name is None or name in c.owed):
        alive = _drain(c, block=True)
    if not c.owed or name is None or name in c.owed:
        _finish()


def _finish() -> None:
    """Stop and reap the child (it has reported everything this process still needed, or has
    exited; what it may be compiling now this process took over: its cache writes are
    atomic); unhook what it still owed."""
    global _child
    c, _child = _child, None
    if c is None:
        return
    _unhook_all(list(c.owed.values()))
    try:
        os.kill(c.pid, signal.SIGTERM)
    except ProcessLookupError:
        pass
    os.close(c.fd)
    os.close(c.skip_fd)
    try:
        os.waitpid(c.pid, 0)
    except ChildProcessError:
        pass


def _stop() -> None:
    """At exit: a child still compiling is stopped and reaped."""
    _finish()


def _forget_in_fork() -> None:
    """In a process forked from this one (a Monte Carlo worker): no child of its own."""
    global _child
    _child = None


def _install_hooks() -> None:
    global _hooks_installed
    if _hooks_installed:
        return
    _hooks_installed = True
    atexit.register(_stop)
    # any later fork (a worker pool) waits until the child is done: no worker compiles
    os.register_at_fork(before=lambda: _wait_for(None), after_in_child=_forget_in_fork)
