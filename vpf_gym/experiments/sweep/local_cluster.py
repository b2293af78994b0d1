"""A one-node Ray cluster apart from this process, as ``ray start --head`` gives a user.

For tests and benchmarks that join a standing cluster with ``address=`` (``--address``)
instead of starting Ray inside the run. The head runs in its own process group and is
stopped through it, never with ``ray stop``, which would also stop every other Ray
instance on the machine.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator, Sequence


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def local_cluster(cpus: int, pythonpath: Sequence[str] = ()) -> Iterator[str]:
    """A Ray head with ``cpus`` CPUs (no dashboard); yields its address, ``host:port``.

    ``pythonpath``: folders its workers import from besides the installed packages (e.g.
    a test's cell functions). Returns once the head says it is up; on exit the head is
    stopped with what it started. Raises ``RuntimeError`` if it does not start.
    """
    ray_cli = shutil.which("ray", path=os.path.dirname(sys.executable))
    if ray_cli is None:
        raise RuntimeError(
            'the ray command is not installed beside this Python: pip install -e ".[dist]"'
        )
    port = _free_port()
    tmp = tempfile.mkdtemp(prefix="vpfray")  # short: Ray's socket paths are length-limited
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([*pythonpath, *filter(None, [env.get("PYTHONPATH")])])
    args = [ray_cli, "start", "--head", "--block", f"--port={port}", f"--num-cpus={cpus}"]
    args += ["--include-dashboard=false", f"--temp-dir={tmp}", "--disable-usage-stats"]
    head = subprocess.Popen(
        args,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        assert head.stdout is not None
        seen = []
        for line in head.stdout:  # the head says when it is up (an event, not a sleep)
            seen.append(line)
            if "Ray runtime started" in line:
                break
        else:
            raise RuntimeError("ray start --head ended without starting:\n" + "".join(seen))
        # Read (and drop) the rest of its output, so that a full pipe never blocks it.
        threading.Thread(target=head.stdout.read, name="ray-head-output", daemon=True).start()
        yield f"127.0.0.1:{port}"
    finally:
        if head.poll() is None:
            os.killpg(head.pid, signal.SIGTERM)  # --block: the head stops what it started
        head.wait(timeout=60)
        shutil.rmtree(tmp, ignore_errors=True)
