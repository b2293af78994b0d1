"""The bridge's C core compiled for the host (``firmware/bridge_host.c``): a line filter
that the firmware tests drive, one request line in, its reply lines out."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).parents[1] / "firmware"
FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2")


def build(folder: Path) -> Path:
    """Compile the host build of the C core into ``folder`` (skips without gcc)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not found: the C core cannot be built on this machine")
    exe = folder / "bridge_host"
    sources = [str(FIRMWARE / "bridge_core.c"), str(FIRMWARE / "bridge_host.c")]
    subprocess.run(
        [gcc, *FLAGS, *sources, "-o", str(exe)], check=True, capture_output=True, timeout=60
    )
    return exe


class Harness:
    """The compiled ``bridge_host`` filter, one request line -> its reply lines."""

    def __init__(self, exe: Path) -> None:
        self.proc = subprocess.Popen(
            [str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1
        )

    def ask(self, line: str, until: str | None = None) -> list[str]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        out = [self.proc.stdout.readline().rstrip("\n")]
        while until is not None and out[-1] != until:
            out.append(self.proc.stdout.readline().rstrip("\n"))
        return out

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=5)
