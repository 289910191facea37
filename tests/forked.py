"""A script run in a process forked from a server that has imported the heavy modules once, instead of a new
interpreter that imports them again (torch, tensordict, torchrl and hydra take about 6 s of CPU per start).

The server is Python's own ``multiprocessing`` forkserver, one per test process, started on first use with
:data:`PRELOAD` imported (and nothing run in them). Each run is a child forked from it that is set up as
``python <script> <args>`` (or ``python -c <code>``) would be:

* its environment, working directory, ``sys.argv`` and ``sys.path`` (the script's directory, then ``PYTHONPATH``,
  then a fresh interpreter's path) are the ones given;
* file descriptors 1 and 2 are the files the caller reads afterwards, so that what its own subprocesses and C code
  write is captured as well; stdin is ``/dev/null``;
* it ends by Python's rules: ``SystemExit``'s code (a message printed to stderr and code 1), an uncaught
  exception's traceback on stderr and code 1, then non-daemon threads joined and ``atexit`` handlers run.

What it shares with the server, and a test must not depend on, is the imported modules and the hash seed: a test
that kills a run, needs its own process group, checks what an import loads, or compares hashes across processes
starts a process of its own with ``subprocess`` (or ``run(..., fresh=True)``). ``TORCHRL_CMDP_TESTS_FRESH=1``
runs every script in a new interpreter instead (the same results, slower).
"""

from __future__ import annotations

import functools
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

#: imported once by the server (they import mujoco and ray as well); none reads at import an environment variable a
#: test sets: matplotlib, which reads MPLBACKEND at import, is not among them, and mujoco reads MUJOCO_GL only when its
#: GL context is first made
PRELOAD = [
    *("torch", "tensordict", "torchrl", "torchrl.collectors", "torchrl.envs", "torchrl.objectives", "hydra"),
    *("omegaconf", "torchrl_cmdp", "torchrl_cmdp.trainers", "torchrl_cmdp.objectives", "torchrl_cmdp.io"),
]


def run(args: list[str], cwd, env: dict[str, str], timeout: float, fresh: bool = False) -> subprocess.CompletedProcess:
    """``subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True,
    timeout=timeout)``, through :func:`start`; ``args`` is ``[script, *argv]`` or ``["-c", code, *argv]``."""
    command = [sys.executable, *args]
    with tempfile.TemporaryDirectory(prefix="forked-") as streams:
        out, err = Path(streams, "stdout"), Path(streams, "stderr")
        child = start(args, cwd, env, stdout=out, stderr=err, fresh=fresh)
        try:
            code = child.wait(timeout)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
            raise subprocess.TimeoutExpired(command, timeout, _read(out), _read(err)) from None
        return subprocess.CompletedProcess(command, code, _read(out), _read(err))


def start(
    args: list[str],
    cwd,
    env: dict[str, str],
    *,
    stdout=os.devnull,
    stderr=os.devnull,
    new_session: bool = False,
    fresh: bool = False,
) -> Child | subprocess.Popen:
    """``subprocess.Popen([sys.executable, *args], cwd=cwd, env=env, start_new_session=new_session)`` with its
    output written to the files ``stdout`` and ``stderr``, in a child of the warm server: a :class:`Child`, the
    part of ``Popen`` the tests use (``pid``, ``poll``, ``wait``, ``send_signal``, ``kill``); ``fresh`` (or
    ``TORCHRL_CMDP_TESTS_FRESH=1``): a ``Popen`` of a new interpreter (for a test of what is imported)."""
    if fresh or os.environ.get("TORCHRL_CMDP_TESTS_FRESH") == "1":
        with open(stdout, "w") as out, open(stderr, "w") as err:
            command = [sys.executable, *args]
            return subprocess.Popen(command, cwd=cwd, env=env, stdout=out, stderr=err, start_new_session=new_session)
    setup = (list(args), str(cwd), dict(env), _fresh_sys_path(), str(stdout), str(stderr), new_session)
    process = _context().Process(target=_main, args=setup)
    process.start()
    return Child(process)


class Child:
    """A run started by :func:`start`: ``poll`` and ``wait`` give its exit code, or ``-signal`` if a signal ended it."""

    def __init__(self, process: multiprocessing.process.BaseProcess) -> None:
        self._process = process
        self.pid: int = process.pid

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
        return self._process.exitcode

    def send_signal(self, signal_number: int) -> None:
        if self._process.exitcode is None:
            os.kill(self.pid, signal_number)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


@functools.cache
def _context() -> multiprocessing.context.BaseContext:
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    return context


@functools.cache
def _fresh_sys_path() -> list[str]:
    """A fresh interpreter's ``sys.path`` after its first entry (the script's directory)."""
    code = "import json, sys; print(json.dumps(sys.path[1:]))"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env).stdout)


def _read(path: Path) -> str:
    """The file as ``text=True`` reads a pipe: the locale's encoding, universal newlines."""
    if not path.is_file():
        return ""
    with open(path, encoding=None, errors="strict", newline=None) as stream:
        return stream.read()


def _main(
    args: list[str], cwd: str, env: dict[str, str], fresh_path: list[str], out: str, err: str, new_session: bool
) -> None:
    """The child: set up as ``python *args`` would be, run, exit by Python's rules (never returns)."""
    if new_session:
        os.setsid()
    import atexit
    import runpy
    import threading
    import traceback
    import types

    for fd, path in ((1, out), (2, err)):
        file = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.dup2(file, fd)
        os.close(file)
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    if "OMP_NUM_THREADS" in env:  # what a fresh torch reads at its first parallel operation
        import torch

        torch.set_num_threads(int(env["OMP_NUM_THREADS"]))
    code = None
    if args[0] == "-c":
        code, sys.argv = args[1], ["-c", *args[2:]]
        first = ""
    else:
        sys.argv = list(args)
        first = str(Path(args[0]).resolve().parent)
    python_path = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:] = [first, *python_path, *fresh_path]
    status = 0
    try:
        if code is None:
            runpy.run_path(args[0], run_name="__main__")
        else:  # as -c does: the code is module __main__
            main = sys.modules["__main__"] = types.ModuleType("__main__")
            exec(compile(code, "<string>", "exec"), main.__dict__)
    except SystemExit as exit_:
        status = _status(exit_)
    except BaseException:  # noqa: BLE001 - the interpreter's top level: print it, code 1
        traceback.print_exc()
        status = 1
    threading._shutdown()  # type: ignore[attr-defined] # non-daemon threads, then atexit, as at interpreter exit
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(status)


def _status(exit_: SystemExit) -> int:
    if exit_.code is None:
        return 0
    if isinstance(exit_.code, int):
        return exit_.code
    print(exit_.code, file=sys.stderr)
    return 1
