"""Checks a recipe runs on its command line before Hydra starts a launcher (docs/scaling.md).

Hydra reports a missing launcher plugin or an unreachable Ray cluster deep inside its own stack (or, for a
cluster nobody listens on, after Ray's connection retries); these checks turn both into one line within seconds.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import secrets
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator, Sequence

from hydra.experimental.callback import Callback

from torchrl_cmdp.utils import unreachable_ray_address

RAY_LAUNCHERS = ("ray", "ray_cluster")
#: Ray's switch for "local instances only": with it at 0, Ray keeps a local instance on the loopback interface
#: (otherwise it resolves 127.0.0.1 to the machine's network address).
LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
RAY_TOKEN = "RAY_AUTH_TOKEN"
RAY_EXTRA = "pip install -e '.[ray]'"


def _override(argv: Sequence[str], key: str) -> str | None:
    for arg in argv:
        name, sep, value = arg.lstrip("+").partition("=")
        if sep and name == key:
            return value
    return None


def check_launcher(argv: Sequence[str]) -> str | None:
    """The problem with the launcher requested in ``argv`` (Hydra overrides), or ``None`` when it can run.

    * ``hydra/launcher=ray|ray_cluster`` without ``hydra-ray-launcher`` and ``ray`` installed;
    * ``hydra.launcher.ray.init.address=host:port`` where nothing listens (checked with a 3 s TCP connect);
    * ``hydra/launcher=ray_cluster`` (``address: auto``) with no Ray cluster started on this machine.
    """
    launcher = _override(argv, "hydra/launcher")
    if launcher not in RAY_LAUNCHERS:
        return None
    if importlib.util.find_spec("ray") is None or importlib.util.find_spec("hydra_plugins.hydra_ray_launcher") is None:
        return f"hydra/launcher={launcher} needs the Ray extra (hydra-ray-launcher and ray): {RAY_EXTRA}"
    address = _override(argv, "hydra.launcher.ray.init.address")
    if address is None and launcher == "ray_cluster":
        address = "auto"
    if address in (None, "null", "local", ""):
        os.environ.setdefault(LOCAL_ONLY, "0")  # the launcher starts a local instance: keep it on 127.0.0.1
        return None
    if address == "auto":
        address = os.environ.get("RAY_ADDRESS") or _recorded_cluster_address()
        if address is None:
            return (
                "hydra.launcher.ray.init.address=auto but no Ray cluster runs on this machine: start one with "
                "`ray start --head`, give its address, or use hydra/launcher=ray for a local Ray instance."
            )
    problem = unreachable_ray_address(address, "hydra.launcher.ray.init.address")
    if problem:
        return problem
    if launcher == "ray":
        return (
            "hydra/launcher=ray starts a local Ray instance; for the cluster at "
            f"{address} use hydra/launcher=ray_cluster hydra.launcher.ray.init.address={address}."
        )
    return None


def _recorded_cluster_address() -> str | None:
    """The address ``ray start --head`` recorded on this machine (Ray's ``ray_current_cluster`` file), if any."""
    path = os.path.join(os.environ.get("RAY_TMPDIR", "/tmp/ray"), "ray_current_cluster")
    try:
        with open(path) as f:
            return f.read().strip() or None
    except OSError:
        return None


def exit_if_launcher_unavailable(recipe: str, argv: Sequence[str] | None = None) -> None:
    """For a recipe's ``__main__``: exit with one line naming the problem (and the extra to install)."""
    problem = check_launcher(sys.argv[1:] if argv is None else argv)
    if problem:
        sys.exit(f"{recipe}: {problem}")


@contextlib.contextmanager
def local_ray_cluster(num_cpus: int = 2) -> Iterator[str]:
    """A Ray head on 127.0.0.1 with ``num_cpus`` CPUs (``ray start --head``), stopped on exit; yields its address.

    Ray stays on the loopback interface only if ``LOCAL_ONLY`` is ``"0"`` before Ray is first imported in the
    processes that connect (the tests set it in ``conftest``); it is set here for the head and its children.
    Ray ≥ 2.59 turns token authentication on for a local head (and ``ray start`` refuses to start without a
    token): unless one is given (``RAY_AUTH_TOKEN``), the head and every process started from here share a fresh
    random token through the environment (nothing is written to ``~/.ray``).
    """
    os.environ[LOCAL_ONLY] = "0"
    os.environ.setdefault(RAY_TOKEN, secrets.token_hex(32))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = shutil.which("ray")
    if ray is None:
        raise RuntimeError(f"the `ray` command is missing: {RAY_EXTRA}")
    subprocess.run(
        [
            ray,
            "start",
            "--head",
            f"--port={port}",
            f"--num-cpus={num_cpus}",
            "--node-ip-address=127.0.0.1",
            "--include-dashboard=false",
            "--disable-usage-stats",
        ],
        check=True,
        capture_output=True,
        timeout=180,
    )
    try:
        yield f"127.0.0.1:{port}"
    finally:
        subprocess.run([ray, "stop", "--force"], capture_output=True, timeout=120)


# ------------------------------------------------------------------------------------------- sweeps that survive
#: set by :class:`SweepSummary` in the process that launches a sweep, read by its jobs
SWEEP_PID = "TORCHRL_CMDP_SWEEP_PID"
JOB_ERROR = "job_error.txt"


def record_job_failure(output_dir: str | os.PathLike, message: str) -> None:
    """Mark a sweep job as failed: ``job_error.txt`` in its directory (read by :class:`SweepSummary`)."""
    path = os.path.join(os.fspath(output_dir), JOB_ERROR)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(message.strip() + "\n")


_watching = False


def exit_with_sweep(period: float = 1.0) -> None:
    """In a launcher's worker process (joblib/loky), exit as soon as the process that launched the sweep dies,
    instead of computing on for nobody. A no-op in the launching process itself and outside sweeps."""
    global _watching
    try:
        parent = int(os.environ.get(SWEEP_PID, "0"))
    except ValueError:
        return
    if _watching or parent in (0, os.getpid()) or os.getppid() != parent:
        return
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(period)
        os._exit(70)  # the sweep is gone: nobody reads this job's results

    threading.Thread(target=watch, name="exit-with-sweep", daemon=True).start()
    _watching = True


class SweepSummary(Callback):
    """A Hydra callback (``hydra.callbacks`` of every recipe): in a multirun every job's failure is its own
    (the others run, docs/scaling.md §failures); at the end the failed jobs are named with their errors and the
    sweep exits non-zero."""

    def on_multirun_start(self, config, **kwargs) -> None:  # noqa: ANN001
        os.environ[SWEEP_PID] = str(os.getpid())

    def on_multirun_end(self, config, **kwargs) -> None:  # noqa: ANN001
        from pathlib import Path

        sweep_dir = Path(str(config.hydra.sweep.dir))
        failed = sorted(sweep_dir.rglob(JOB_ERROR))
        if failed:
            lines = [f"{len(failed)} job(s) of the sweep in {sweep_dir} failed (the others ran):"]
            for path in failed:
                first = path.read_text().strip().splitlines()[0] if path.stat().st_size else ""
                lines.append(f"  {path.parent.relative_to(sweep_dir)}: {first}")
            sys.exit("\n".join(lines))
