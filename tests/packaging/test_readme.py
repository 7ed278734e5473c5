"""The documentation's commands work as written, and its relative links lead somewhere.

Documents: README.md, every docs/*.md and benchmarks/README.md. README.md must hold at
least one runnable block; the other pages may hold none.

Marker: a fenced code block opened with ```bash whose first line is exactly

    # readme-test

is runnable. Each such block runs on its own with `bash -e -o pipefail`, in a fresh
temporary folder that holds a copy of the repository's examples/ folder, with this
install's commands (siwnet, siwnet-infer, python3) first on PATH; the test asserts exit
code 0. So a runnable block starts from `examples/...` paths, never from repository
files, writes only inside its folder, and takes seconds, not minutes. Blocks without the
marker (docker, make targets that build environments, slow checks) are shown, not run.
To make a block runnable, add the marker line as its first line.

Links: every relative markdown link or image, [text](path) or [text](path#anchor), outside
code, must name a file or folder that exists (relative to the page), and an anchor into a
markdown page must match one of its headings (GitHub's heading ids).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest


def repository_root() -> Path:
    """The first folder above this file that holds pyproject.toml."""
    here = Path(__file__).resolve()
    for folder in here.parents:
        if (folder / "pyproject.toml").is_file():
            return folder
    raise RuntimeError(f"no pyproject.toml in any folder above {here}")


REPO = repository_root()
README = REPO / "README.md"
MARKER = "# readme-test"
FENCE = re.compile(r"^```(\S*)\s*$")


def documents() -> list[Path]:
    """README.md first, then docs/*.md and benchmarks/README.md (those that exist)."""
    pages = [README, *sorted((REPO / "docs").glob("*.md")), REPO / "benchmarks" / "README.md"]
    return [page for page in pages if page.is_file()]


def name(page: Path) -> str:
    return page.relative_to(REPO).as_posix()


def fenced_blocks(text: str, source: str = "README.md") -> list[tuple[str, str, str, int]]:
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
    assert language is None, f"{source}: the code block opened on line {start} is never closed"
    return blocks


def runnable_blocks(page: Path) -> list[tuple[str, str, int]]:
    return [
        (body, heading, line)
        for language, body, heading, line in fenced_blocks(page.read_text(), name(page))
        if language == "bash" and body.splitlines()[:1] == [MARKER]
    ]


def all_runnable_blocks() -> list[tuple[Path, str, str, int]]:
    return [(page, *block) for page in documents() for block in runnable_blocks(page)]


def block_id(block) -> str:
    page, _, heading, line = block
    return f"{name(page)}:{re.sub(r'[^a-z0-9]+', '-', heading.lower()).strip('-')}-line{line}"


def test_readme_has_runnable_blocks():
    assert runnable_blocks(README), f"no ```bash block in README.md starts with {MARKER!r}"


@pytest.mark.parametrize("page", documents(), ids=name)
def test_no_marker_outside_bash_blocks(page):
    misplaced = [
        line
        for language, body, _, line in fenced_blocks(page.read_text(), name(page))
        if body.splitlines()[:1] == [MARKER] and language != "bash"
    ]
    assert not misplaced, (
        f"{name(page)}: {MARKER!r} in blocks that are not ```bash (lines {misplaced}): they would never run"
    )


def test_fenced_blocks_are_found_with_their_heading():
    text = "# Top\n\n## Usage\n\n```bash\n# readme-test\necho hi\n```\n\n```python\nprint(1)\n```\n"
    assert fenced_blocks(text) == [("bash", "# readme-test\necho hi", "Usage", 5), ("python", "print(1)", "Usage", 10)]


def test_documents_cover_readme_and_docs():
    pages = documents()
    assert pages[0] == README
    assert set(sorted((REPO / "docs").glob("*.md"))) <= set(pages)


@pytest.mark.parametrize("block", all_runnable_blocks(), ids=block_id)
@pytest.mark.slow
def test_readme_block_runs(block, tmp_path):
    page, body, heading, line = block
    where = f"{name(page)} line {line}"
    shutil.copytree(REPO / "examples", tmp_path / "examples")
    script = tmp_path.parent / f"{tmp_path.name}-block.sh"
    script.write_text(body + "\n")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run(
        ["bash", "-e", "-o", "pipefail", str(script)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    assert result.returncode == 0, (
        f"{where} ({heading}) exited {result.returncode}:\n{result.stdout[-1500:]}\n{result.stderr[-1500:]}"
    )


# Links ---------------------------------------------------------------------------------

LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
INLINE_CODE = re.compile(r"(`+)(?:(?!\1).)+?\1")
EXTERNAL = re.compile(r"^(?:[a-z][a-z0-9+.-]*:|//)", re.IGNORECASE)


def prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, text) of the lines outside fenced and indented code blocks."""
    lines, fenced, indented, previous = [], False, False, ""
    for number, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif not fenced:
            # An indented code block starts after a blank line and runs while lines stay indented.
            indented = line.startswith("    ") and (indented or not previous.strip())
            if not indented:
                lines.append((number, line))
        previous = line
    return lines


def links(text: str) -> list[tuple[int, str]]:
    """(line number, target) of every markdown link and image outside code."""
    return [
        (number, match[1]) for number, line in prose_lines(text) for match in LINK.finditer(INLINE_CODE.sub("", line))
    ]


def heading_ids(text: str) -> set[str]:
    """GitHub's ids for a page's headings: lower case, punctuation dropped, spaces to hyphens."""
    ids, seen = set(), {}
    for _, line in prose_lines(text):
        heading = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not heading:
            continue
        slug = re.sub(r"[^\w\- ]", "", heading[1].lower()).replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        ids.add(slug if count == 0 else f"{slug}-{count}")
    return ids


def test_links_are_found():
    text = (
        'See [x](docs/a.md), ![p](b.png) and [y](../c.md#part "title"), not `[z](d.md)`,\n'
        "[web](https://example.org) and [here](#top).\n\n```\n[w](e.md)\n```\n\n    [v](f.md)\n"
    )
    assert links(text) == [(1, "docs/a.md"), (1, "b.png"), (1, "../c.md#part"), (2, "https://example.org"), (2, "#top")]
    assert heading_ids("# Top\n## Inference: `siwnet-infer`\n## Top\n") == {"top", "inference-siwnet-infer", "top-1"}


@pytest.mark.parametrize("page", documents(), ids=name)
def test_relative_links_point_to_existing_files(page):
    broken = []
    for line, target in links(page.read_text()):
        if EXTERNAL.match(target):
            continue
        path, _, anchor = target.partition("#")
        destination = (page.parent / path).resolve() if path else page
        if not destination.exists():
            broken.append(f"line {line}: {target} ({destination} does not exist)")
        elif anchor and destination.suffix == ".md" and anchor not in heading_ids(destination.read_text()):
            broken.append(f"line {line}: {target} (no heading #{anchor} in {destination})")
    assert not broken, f"{name(page)}: broken links:\n" + "\n".join(broken)
