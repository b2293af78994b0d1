"""The documentation's Python snippets run as written; the packaging metadata is current.

Every ```python block of README.md and docs/real_robot.md is executed, in order, in one
namespace per file (so the README's agent snippet uses the env of the snippet before
it). A block whose first line is ``# needs hardware`` is only compiled: it needs a
real EV3 and webcam.
"""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
HARDWARE = "# needs hardware"
DOCS = ("README.md", "docs/real_robot.md")


def python_blocks(doc: str) -> list[str]:
    """The ```python blocks of ``doc``, dedented (fences may be indented in lists)."""
    blocks, current, indent = [], None, ""
    for line in (ROOT / doc).read_text(encoding="utf-8").splitlines():
        if current is None:
            m = re.match(r"^(\s*)```python\s*$", line)
            if m:
                current, indent = [], m.group(1)
        elif line.strip() == "```" and line.startswith(indent):
            blocks.append(textwrap.dedent("\n".join(current)) + "\n")
            current = None
        else:
            current.append(line)
    assert current is None, f"{doc}: unterminated ```python block"
    return blocks


def needs_hardware(block: str) -> bool:
    return block.lstrip().startswith(HARDWARE)


def test_readme_has_the_env_agent_dry_run_and_hardware_snippets() -> None:
    blocks = python_blocks("README.md")
    run = [b for b in blocks if not needs_hardware(b)]
    skipped = [b for b in blocks if needs_hardware(b)]
    assert any('gym.make("VisualPathFollow-v1"' in b for b in run)
    assert any("FeasibleNMPC.from_env(env)" in b and "RealRobotEnv" not in b for b in run)
    assert any('"vpf_gym/RealRobot-v0", link="sim", source="sim"' in b for b in run)
    assert len(skipped) == 1 and 'link="ev3:/dev/rfcomm0"' in skipped[0]


@pytest.mark.parametrize("doc", DOCS)
def test_python_snippets_run_as_written(
    doc: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # whatever a snippet writes lands here
    monkeypatch.setattr("builtins.input", _no_operator)  # a dry run asks nobody
    namespace: dict[str, object] = {"__name__": "__docs__"}
    blocks = python_blocks(doc)
    assert blocks, f"{doc} has no python blocks"
    for i, block in enumerate(blocks):
        code = compile(block, f"{doc} python block {i + 1}", "exec")
        if needs_hardware(block):
            # skipping must not hide a dry run: hardware blocks open a serial port
            assert 'link="sim"' not in block and "source=0" in block, block
            continue
        exec(code, namespace)
    if doc == "README.md":  # the snippets did what they say
        obs, info = namespace["obs"], namespace["info"]
        assert isinstance(obs, np.ndarray) and obs.dtype == np.uint8
        assert info["path_visible"] and not namespace["terminated"]


def _no_operator(prompt: str = "") -> str:
    raise AssertionError(f"a documented dry run asked for input: {prompt!r}")


def test_docs_name_the_real_extra() -> None:
    text = (ROOT / "docs/real_robot.md").read_text(encoding="utf-8")
    assert 'pip install ".[real]"' in text


def test_license_is_an_spdx_string() -> None:
    """PEP 639: a TOML table is deprecated (setuptools errors from 2027-02-18)."""
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert meta["project"]["license"] == "MIT"
    requires = meta["build-system"]["requires"]
    match = [r for r in requires if r.replace(" ", "").startswith("setuptools>=")]
    assert match, requires
    minimum = tuple(int(x) for x in match[0].split(">=")[1].split(".")[:1])
    assert minimum >= (77,)  # the first setuptools that reads SPDX license strings
