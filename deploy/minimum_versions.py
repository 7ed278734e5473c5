"""The base install's declared lower bounds as exact pins, one `name==version` a line:

    python3 deploy/minimum_versions.py [pyproject.toml] > minimums.txt

`make test-minimums` installs these into an environment of their own and runs the
deployment-side tests there, so the lower bounds in pyproject.toml are versions a test run
used. A base dependency without a `>=` bound is an error (exit 2): its oldest version
would be untested.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def minimum_pins(pyproject: Path) -> list[str]:
    # The [project] table's `dependencies = [...]` list, read without tomllib (Python 3.11+).
    block = re.search(r"^dependencies = \[(.*?)^\]", pyproject.read_text(), re.MULTILINE | re.DOTALL)
    if not block:
        raise ValueError("no dependencies = [...] list")
    dependencies = re.findall(r'^\s*"([^"]+)"', block.group(1), re.MULTILINE)
    pins = []
    for requirement in dependencies:
        found = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)\s*>=\s*([0-9][0-9A-Za-z.]*)\s*(,.*)?", requirement)
        if not found:
            raise ValueError(f"{requirement!r} has no lower bound (name>=version)")
        pins.append(f"{found.group(1)}=={found.group(2)}")
    return pins


def main(argv: list[str]) -> int:
    path = Path(argv[0]) if argv else REPO / "pyproject.toml"
    try:
        print("\n".join(minimum_pins(path)))
    except (OSError, ValueError) as error:
        print(f"minimum_versions.py: {path}: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
