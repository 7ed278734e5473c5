"""The README's commands work as written: each runnable command block is run here.

Marker: a fenced code block opened with ```bash whose first line is exactly

    # readme-test

is runnable. Each such block runs on its own with `bash -e -o pipefail`, in a fresh
temporary folder that holds a copy of the repository's examples/ folder, with this
install's commands (siwnet, siwnet-infer, python3) first on PATH; the test asserts exit
code 0. So a runnable block starts from `examples/...` paths, never from repository
files, writes only inside its folder, and takes seconds, not minutes. Blocks without the
marker (docker, make targets that build environments, slow checks) are shown, not run.
To make a block runnable, add the marker line as its first line.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
MARKER = "# readme-test"
FENCE = re.compile(r"^```(\S*)\s*$")


def fenced_blocks(text: str) -> list[tuple[str, str, str, int]]:
    """(language, body, section heading, line number) of every fenced block."""
    blocks, heading, language, body, start = [], "", None, [], 0
    for number, line in enumerate(text.splitlines(), 1):
        fence = FENCE.match(line.strip()) if line.lstrip().startswith("```") else None
        if language is None:
            if line.startswith("#") and not line.startswith("#!"):
                heading = line.lstrip("#").strip()
            elif fence:
                language, body, start = fence[1], [], number
        elif line.strip() == "```":
            blocks.append((language, "\n".join(body), heading, start))
            language = None
        else:
            body.append(line)
    assert language is None, f"README.md: the code block opened on line {start} is never closed"
    return blocks


def runnable_blocks() -> list[tuple[str, str, int]]:
    return [(body, heading, line) for language, body, heading, line in fenced_blocks(README.read_text())
            if language == "bash" and body.splitlines()[:1] == [MARKER]]


def block_id(block) -> str:
    _, heading, line = block
    return f"{re.sub(r'[^a-z0-9]+', '-', heading.lower()).strip('-')}-line{line}"


def test_readme_has_runnable_blocks_and_no_marker_outside_bash_blocks():
    assert runnable_blocks(), f"no ```bash block in README.md starts with {MARKER!r}"
    misplaced = [line for language, body, _, line in fenced_blocks(README.read_text())
                 if body.splitlines()[:1] == [MARKER] and language != "bash"]
    assert not misplaced, f"README.md: {MARKER!r} in blocks that are not ```bash (lines {misplaced}): they would never run"


def test_fenced_blocks_are_found_with_their_heading():
    text = "# Top\n\n## Usage\n\n```bash\n# readme-test\necho hi\n```\n\n```python\nprint(1)\n```\n"
    assert fenced_blocks(text) == [("bash", "# readme-test\necho hi", "Usage", 5), ("python", "print(1)", "Usage", 10)]


@pytest.mark.parametrize("block", runnable_blocks(), ids=block_id)
def test_readme_block_runs(block, tmp_path):
    body, heading, line = block
    from siwnet.models import DEFAULT_MODEL

    examples = REPO / "examples"
    if "examples/" in body and not any(examples.glob("frames/*")):
        pytest.skip(f"README line {line} uses examples/frames, which is not in the repository yet")
    # siwnet-infer without --model runs the bundled model.
    if "siwnet-infer" in body and "--model" not in body and not Path(DEFAULT_MODEL).is_file():
        pytest.skip(f"README line {line} runs the bundled model {Path(DEFAULT_MODEL).name}, not in the repository yet")
    if examples.is_dir():
        shutil.copytree(examples, tmp_path / "examples")
    script = tmp_path.parent / f"{tmp_path.name}-block.sh"
    script.write_text(body + "\n")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run(["bash", "-e", "-o", "pipefail", str(script)], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, (f"README.md line {line} ({heading}) exited {result.returncode}:\n"
                                    f"{result.stdout[-1500:]}\n{result.stderr[-1500:]}")
