"""The recipe tests' runs forked from a warm server (tests/forked.py) are set up as a new interpreter would be: the
same exit code, stdout and stderr for a script and for ``-c`` code, a kill ends it, a new session is its own group."""

import os
import signal
import textwrap
import time

from tests import forked

SCRIPT = textwrap.dedent(
    """
    import atexit, os, subprocess, sys, threading, time
    import torch
    atexit.register(lambda: print("atexit ran", flush=True))
    threading.Thread(target=lambda: (time.sleep(0.2), print("thread joined", flush=True))).start()
    print(__name__, os.path.basename(__file__), sys.argv[1:], os.path.basename(os.getcwd()), os.environ.get("PROBE"))
    print(os.path.basename(sys.path[0]), sys.path[1] == os.environ["EXTRA"], torch.get_num_threads(), flush=True)
    subprocess.run([sys.executable, "-c", "import os; os.write(1, b'fd 1 of a subprocess\\\\n')"])
    print("to stderr", file=sys.stderr)
    sys.exit("a message: code 1")
    """
)


def _both(args, cwd, env):
    return [forked.run(args, cwd, env, timeout=300, fresh=fresh) for fresh in (True, False)]


def test_a_forked_script_exits_prints_and_reads_its_setup_as_a_new_interpreter(tmp_path):
    (tmp_path / "scripts").mkdir()
    script = tmp_path / "scripts" / "probe.py"
    script.write_text(SCRIPT)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PROBE": "yes", "EXTRA": str(tmp_path), "PYTHONPATH": str(tmp_path)}
    fresh, warm = _both([str(script), "a=1", "b"], tmp_path, env)
    assert fresh.returncode == warm.returncode == 1
    assert fresh.stdout == warm.stdout
    assert warm.stdout.splitlines() == [
        f"__main__ probe.py ['a=1', 'b'] {tmp_path.name} yes",
        "scripts True 1",
        "fd 1 of a subprocess",
        "thread joined",
        "atexit ran",
    ]
    assert fresh.stderr == warm.stderr == "to stderr\na message: code 1\n"


def test_forked_code_ends_with_an_uncaught_exception_as_python_c_does(tmp_path):
    code = "import sys; print(__name__, sys.argv, repr(sys.path[0])); raise ValueError('boom')"
    fresh, warm = _both(["-c", code], tmp_path, dict(os.environ))
    assert fresh.returncode == warm.returncode == 1
    assert fresh.stdout == warm.stdout == "__main__ ['-c'] ''\n"
    assert warm.stderr.startswith("Traceback (most recent call last):\n")
    assert fresh.stderr.splitlines()[-1] == warm.stderr.splitlines()[-1] == "ValueError: boom"


def test_a_started_child_is_killed_and_a_new_session_is_its_own_group(tmp_path):
    stdout = tmp_path / "out"
    code = "import os, time; print(os.getpgid(0), flush=True); time.sleep(600)"
    child = forked.start(["-c", code], tmp_path, dict(os.environ), stdout=stdout, new_session=True)
    deadline = time.monotonic() + 120
    while not (stdout.is_file() and stdout.read_text().endswith("\n")):
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.01)
    assert int(stdout.read_text()) == child.pid != os.getpgid(0)
    os.killpg(child.pid, signal.SIGKILL)
    assert child.wait(timeout=60) == -signal.SIGKILL
