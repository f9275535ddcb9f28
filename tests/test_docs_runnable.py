"""The command blocks of README.md and docs/*.md marked runnable run as written.

A block is marked by an HTML comment on the line before its fence (a reader of the rendered page does not
see it)::

    <!-- runnable -->
    ```
    .venv/bin/compass-eol simulate -o cal.csv --unit-seed 3
    ```

``<!-- runnable: exit 2 -->`` says the block's commands end with that status instead of 0. The runnable blocks
of one document run in order in one empty folder, as a reader following the document does, each command
(lines joined at a trailing backslash; ``#`` comments are bash's) by bash with the venv's bin first on PATH
and ``.venv`` in the folder linking to this venv, so ``.venv/bin/compass-eol`` runs as written. Mark only
blocks that are cheap and need nothing outside the folder (no device, no database, no browser)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARKER = re.compile(r"^<!-- runnable(?::\s*exit (\d+))? -->\s*$")
#: Each command's bound: a runnable block is a cheap one.
TIMEOUT_S = 120


def runnable_blocks(text: str, name: str = "?") -> list[tuple[int, int, list[str]]]:
    """(line of the marker, exit status, commands) of each block marked runnable in ``text``."""
    lines = text.splitlines()
    blocks = []
    for i, ln in enumerate(lines):
        m = MARKER.match(ln)
        if not m:
            assert "<!-- runnable" not in ln, f"{name}:{i + 1}: not a runnable marker: {ln!r}"
            continue
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        assert j < len(lines) and lines[j].startswith("```"), f"{name}:{i + 1}: a runnable marker not before a block"
        body = []
        for k in range(j + 1, len(lines)):
            if lines[k].startswith("```"):
                break
            body.append(lines[k])
        else:
            raise AssertionError(f"{name}:{i + 1}: the runnable block is not closed")
        commands, pending = [], ""
        for ln2 in body:
            pending += ln2[:-1] + " " if ln2.endswith("\\") else ln2
            if not ln2.endswith("\\"):
                if pending.strip() and not pending.lstrip().startswith("#"):
                    commands.append(pending.strip())
                pending = ""
        assert commands, f"{name}:{i + 1}: a runnable block with no command"
        blocks.append((i + 1, int(m.group(1) or 0), commands))
    return blocks


def _marked() -> list[Path]:
    return [p for p in DOCS if runnable_blocks(p.read_text(encoding="utf-8"), p.name)]


def test_the_marker_is_read():
    text = ("x\n<!-- runnable -->\n```\na --b \\\n   c   # why\n# a comment\n\nd\n```\n\n<!-- runnable: exit 2 -->\n\n"
            "```console\ne\n```\n```\nnot marked\n```\n")
    assert runnable_blocks(text) == [(2, 0, ["a --b     c   # why", "d"]), (11, 2, ["e"])]
    with pytest.raises(AssertionError, match="not before a block"):
        runnable_blocks("<!-- runnable -->\ntext\n")
    with pytest.raises(AssertionError, match="not a runnable marker"):
        runnable_blocks("<!-- runnable exit=2 -->\n```\na\n```\n")


def test_the_readme_has_runnable_blocks():
    assert ROOT / "README.md" in _marked()


@pytest.mark.slow
@pytest.mark.parametrize("doc", _marked(), ids=lambda p: p.name)
def test_runnable_blocks_run(doc: Path, tmp_path: Path):
    venv = Path(sys.prefix)
    (tmp_path / ".venv").symlink_to(venv, target_is_directory=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith("COMPASS_EOL_")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    for line, status, commands in runnable_blocks(doc.read_text(encoding="utf-8"), doc.name):
        for cmd in commands:
            p = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], cwd=tmp_path, env=env,
                               stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=TIMEOUT_S)
            assert p.returncode == status, (f"{doc.name}:{line}: `{cmd}` exited {p.returncode}, the doc says "
                                            f"{status}\nstdout:\n{p.stdout[-2000:]}\nstderr:\n{p.stderr[-2000:]}")
