"""The runnable blocks of the README and docs/: each fenced block right after a
`<!-- runnable -->` line is run as written (sh with bash -e, python with this interpreter)
in a fresh `tsuya demo --jobs jobs` folder of its own, the installed `tsuya` first on
PATH, and must exit 0. Each block stands alone: it reads only what the demo set-up and the
block itself wrote."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARK = "<!-- runnable -->"
FENCE = re.compile(r"^```(\w+)\n(.*?)^```$", re.S | re.M)
BLOCK_TIMEOUT_S = 600  # a block that hangs fails instead of holding the suite


def runnable_blocks() -> list[tuple[str, str, str]]:
    """(id, language, code) of every block marked runnable, in reading order."""
    found = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for n, part in enumerate(text.split(MARK)[1:], 1):
            m = FENCE.match(part.lstrip("\n"))
            if m is None:
                raise AssertionError(f"{doc.name}: runnable mark {n} is not followed by a block")
            found.append((f"{doc.name}-{n}", m.group(1), m.group(2)))
    return found


BLOCKS = runnable_blocks()


def test_the_readme_marks_its_commands_runnable():
    """The README's first render, Python, avatar and farm blocks are all marked (a mark
    lost in an edit would silently stop them being run)."""
    readme = [b for b in BLOCKS if b[0].startswith("README")]
    assert {lang for _, lang, _ in readme} == {"sh", "python"}
    assert len(readme) >= 4


@pytest.fixture
def demo_dir(tmp_path) -> Path:
    """A folder as a wheel's user makes one: `tsuya demo --jobs DIR/jobs`."""
    d = tmp_path
    tsuya = Path(sys.executable).with_name("tsuya")
    subprocess.run([str(tsuya), "demo", "--jobs", str(d / "jobs")], check=True, timeout=300)
    (d / "out").mkdir()
    return d


@pytest.mark.parametrize(("name", "lang", "code"), BLOCKS, ids=[b[0] for b in BLOCKS])
def test_block_runs(name, lang, code, demo_dir):
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    if lang == "python":
        cmd = [sys.executable, "-c", code]
    elif lang == "sh":
        cmd = ["bash", "-e", "-c", code]
    else:
        pytest.fail(f"{name}: a runnable block must be sh or python, not {lang}")
    r = subprocess.run(
        cmd, cwd=demo_dir, env=env, capture_output=True, text=True, timeout=BLOCK_TIMEOUT_S
    )
    assert r.returncode == 0, (
        f"{name} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    )
