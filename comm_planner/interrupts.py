"""Clean stops: what SIGINT, SIGTERM and SIGHUP do in a command, its pool workers and its nodes.

A command stops the same way whether the signal went to it alone or to its whole process group
(a terminal's Ctrl-C, `kill -- -PGID`, a CI job's timeout):

- the command's process (`stop_on_signals`): the first stop signal raises `Interrupted` (a
  KeyboardInterrupt that knows its signal) in the main thread, so every `finally` and pool
  shutdown runs; further signals during that clean-up are ignored. The dispatcher prints one
  line (`stop_line`: what was interrupted and what was kept) and exits 128 + the signal
  (130 SIGINT, 143 SIGTERM).
- pool workers (`worker_pool`): start with the stop signals blocked (inherited from the
  parent, which starts them all at once inside `deferred_signals`) until their initializer has
  run, then ignore SIGINT (the parent decides, so a Ctrl-C to the group cannot print a
  traceback from every worker), exit quietly on SIGTERM (removing the temporary file of a
  result being written), and get a signal from the kernel when the parent dies, even by
  SIGKILL (prctl PR_SET_PDEATHSIG): SIGKILL while they start (importing torch takes seconds,
  and there is nothing to clean up yet; the initializer is sent by name, so nothing heavy is
  imported before the request), SIGTERM once they run jobs. When the parent is
  interrupted, the pool's pending jobs are cancelled and its workers terminated, then reaped:
  no worker outlives the command. A result a worker wrote before the stop is complete (every
  result file is written atomically), so a resumed run takes it and redoes only the rest.
- `deferred_signals()`: a short section that must not be cut (replacing a bag folder by its new
  version) runs with the stop signals blocked; a signal that came meanwhile acts after it.

Pure standard library: imported by every part of the suite.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PR_SET_PDEATHSIG = 1   # linux/prctl.h


class Interrupted(KeyboardInterrupt):
    """A stop signal arrived; `signum` says which (the exit status is 128 + signum)."""

    def __init__(self, signum: int) -> None:
        super().__init__(f'signal {signum}')
        self.signum = int(signum)


def exit_status(exc: BaseException) -> int:
    """128 + the signal of an Interrupted (130 for a plain KeyboardInterrupt, i.e. SIGINT)."""
    return 128 + int(getattr(exc, 'signum', signal.SIGINT))


def signal_name(exc: BaseException) -> str:
    return signal.Signals(int(getattr(exc, 'signum', signal.SIGINT))).name


_state = {'stopping': False}


def _raise_once(signum: int, _frame: object) -> None:
    if _state['stopping']:
        return   # the clean-up of the first signal is running: let it finish
    _state['stopping'] = True
    raise Interrupted(signum)


def stopping() -> bool:
    """True once a stop signal arrived in this process."""
    return _state['stopping']


def install_stop_handlers() -> dict[int, Any]:
    """Make the stop signals raise Interrupted in the main thread (once; see stop_on_signals);
    returns the handlers they had."""
    sigs = [s for s in STOP_SIGNALS
            if s != signal.SIGHUP or signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN]
    old: dict[int, Any] = {s: signal.getsignal(s) for s in sigs}
    _state['stopping'] = False
    for s in sigs:
        signal.signal(s, _raise_once)
    return old


@contextmanager
def stop_on_signals() -> Iterator[None]:
    """SIGINT, SIGTERM (and SIGHUP, unless inherited ignored, as under `nohup`) raise
    Interrupted in the main thread while the block runs; the old handlers come back after it.

    SIGINT is set although Python may have left it ignored: a non-interactive shell starts every
    `cmd &` with SIGINT ignored, and a command started that way would never stop on it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = install_stop_handlers()
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextmanager
def deferred_signals() -> Iterator[None]:
    """Block the stop signals for the duration of the block (main thread, Linux); a signal
    that arrived meanwhile is delivered when the block ends."""
    if threading.current_thread() is not threading.main_thread() or \
            not hasattr(signal, 'pthread_sigmask'):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def die_with_parent(sig: int = signal.SIGTERM, parent_pid: int | None = None) -> None:
    """Ask the kernel for `sig` when the parent dies, even by SIGKILL (Linux; else nothing).
    `parent_pid`: the expected parent; when it already died before the request, exit now."""
    if not sys.platform.startswith('linux'):
        return
    import ctypes
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        return   # not fatal: only the safety net is lost
    if parent_pid is not None and os.getppid() != parent_pid:
        os.kill(os.getpid(), sig)


# temporary files being written in this process (io/files.py's atomic writer): removed by a
# worker that a stop signal ends, which leaves no Python clean-up to run
PENDING_FILES: set[str] = set()


def _quiet_exit(signum: int, _frame: object) -> None:
    for f in list(PENDING_FILES):
        try:
            os.unlink(f)
        except OSError:
            pass
    os._exit(128 + signum)


def initializer_name(fn: Callable[[], None] | None) -> str:
    """'module:qualname' of a pool initializer ('' for none): sent to a spawned worker as a
    name, so that unpickling its start-up arguments imports nothing heavy (torch) before the
    worker has asked to die with its parent."""
    return '' if fn is None else f'{fn.__module__}:{fn.__qualname__}'


def _init_worker(parent_pid: int, init_name: str) -> None:
    # the worker starts with the stop signals blocked (worker_pool starts it so); it ignores
    # SIGINT (the parent decides) and ends quietly on SIGTERM / SIGHUP before anything else
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _quiet_exit)
    if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
        signal.signal(signal.SIGHUP, _quiet_exit)
    # during start-up (seconds of importing torch on a loaded machine) there is nothing to
    # clean up: a parent that dies then, or died already, takes the worker with it at once
    die_with_parent(signal.SIGKILL, parent_pid)
    if hasattr(signal, 'pthread_sigmask'):   # a SIGTERM that came meanwhile acts now
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    if init_name:
        import importlib
        module, _, name = init_name.partition(':')
        init: Any = importlib.import_module(module)
        for part in name.split('.'):
            init = getattr(init, part)
        init()
    # running jobs: SIGTERM, whose handler removes the temporary file of a result being written
    die_with_parent(signal.SIGTERM, parent_pid)


def _noop() -> None:
    return None


@contextmanager
def worker_pool(workers: int, initializer: Callable[[], None] | None = None,
                context: str = 'spawn') -> Iterator[cf.ProcessPoolExecutor]:
    """A ProcessPoolExecutor whose workers stop with the command (see the module docstring).

    On any exception out of the block (Interrupted above all), pending jobs are cancelled and
    the workers terminated and reaped before the exception goes on; on a normal end the pool
    shuts down as usual (waiting for its jobs)."""
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context(context),
                                  initializer=_init_worker,
                                  initargs=(os.getpid(), initializer_name(initializer)))
    try:
        with deferred_signals():   # start every worker now, with the stop signals blocked
            for _ in range(workers):
                pool.submit(_noop)   # (the pool starts a worker per submit up to `workers`)
        yield pool
    except BaseException:
        with deferred_signals():
            terminate_pool(pool)
        raise
    pool.shutdown(wait=True)


def terminate_pool(pool: cf.ProcessPoolExecutor, grace_s: float = 2.0) -> None:
    """Cancel what has not started, SIGTERM every worker, wait up to grace_s, SIGKILL the rest."""
    procs = list((getattr(pool, '_processes', None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    t_end = time.monotonic() + grace_s
    for p in procs:
        p.join(timeout=max(0.0, t_end - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(timeout=1.0)


def files_since(folder: Path | None, pattern: str, t0_s: float) -> int:
    """How many files under `folder` matching `pattern` were written at or after wall time t0_s
    (the results a stopped command leaves for the next run)."""
    if folder is None or not Path(folder).is_dir():
        return 0
    n = 0
    for f in Path(folder).glob(pattern):
        try:
            n += f.is_file() and f.stat().st_mtime >= t0_s
        except OSError:
            continue
    return n


# what a stopped command leaves: (its result files under --out, the text; {out}: --out, {n}: how
# many of those files it wrote before the stop)
KEPT = {
    'convert-ngsim': ('*/pair.yaml', '{n} finished pair bag(s) kept in {out} (the bag being '
                      'written was discarded; index.yaml and summary.yaml not written); run it '
                      'again with --force to finish'),
    'calibrate': ('', 'nothing written ({out} unchanged)'),
    'evaluate': ('pairs/*.json', '{n} pair result(s) finished before the stop kept in '
                 '{out}/pairs; the same command resumes from them'),
    'compare-readings': ('*/pairs/*.json', '{n} pair result(s) finished before the stop kept in '
                         '{out}; the same command resumes from them'),
    'simulate': ('episodes/**/*.json', '{n} episode(s) finished before the stop kept in '
                 '{out}/episodes (no README yet); the same command resumes from them'),
    'diagnose-channel': ('', 'nothing written ({out} unchanged)'),
    'report': ('', 'nothing written ({out} unchanged)'),
    'run': ('', 'the nodes were stopped; the replay did not finish'),
}


def stop_line(command: str, exc: BaseException, args: Any, t0_s: float) -> str:
    """The one line a stopped command prints: which signal stopped what, and what was kept."""
    out = getattr(args, 'out', None)
    pattern, kept = KEPT.get(command, ('', 'stopped'))
    if command == 'run' and getattr(args, 'record', None):
        kept += f'; the recording in {args.record} holds what came before the stop'
    n = files_since(out, pattern, t0_s) if pattern else 0
    return (f'comm-planner {command}: interrupted by {signal_name(exc)} after '
            f'{time.time() - t0_s:.0f} s; {kept.format(out=out, n=n)}.')
