"""mypy on the siwnet.* packages, laid out as they are installed.

pyproject.toml's package-dir maps top-level folders (runtime/, calibration/, ...) onto the
siwnet.* import names; mypy cannot read that mapping, so this links the installed layout under
build/typecheck, runs mypy there with the [tool.mypy] settings of pyproject.toml (which name
the packages checked) and prints each path as the repository's own file. The exit status is mypy's.

    .venv/bin/python .ci/typecheck.py [mypy options]
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from mypy import api

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: mypy brings tomli
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
TREE = Path("build/typecheck")  # pyproject.toml's mypy_path, relative to ROOT


def link_tree(package_dir: dict[str, str]) -> dict[str, str]:
    """Link each package's folder at its import path under TREE; return the tree's prefixes -> folders."""
    shutil.rmtree(ROOT / TREE, ignore_errors=True)
    prefixes = {}
    for name, folder in sorted(package_dir.items()):
        place = ROOT / TREE / Path(*name.split("."))
        place.parent.mkdir(parents=True, exist_ok=True)
        if any(other.startswith(name + ".") for other in package_dir):
            # A package with subpackages from other folders: its own files are linked one by one.
            place.mkdir()
            for entry in (ROOT / folder).iterdir():
                if entry.suffix in (".py", ".pyi") or (entry / "__init__.py").exists():
                    (place / entry.name).symlink_to(entry)
        else:
            place.symlink_to(ROOT / folder, target_is_directory=True)
        prefixes[f"{TREE / Path(*name.split('.'))}/"] = f"{folder}/"
    return prefixes


def main(argv: list[str]) -> int:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    prefixes = link_tree(config["tool"]["setuptools"]["package-dir"])
    longest_first = sorted(prefixes.items(), key=lambda item: -len(item[0]))
    out, err, status = api.run(["--config-file", str(ROOT / "pyproject.toml"), *argv])
    for line in out.splitlines():
        for prefix, folder in longest_first:
            if line.startswith(prefix):
                line = folder + line[len(prefix) :]
                break
        print(line)
    sys.stderr.write(err)
    return status


if __name__ == "__main__":
    import os

    os.chdir(ROOT)
    sys.exit(main(sys.argv[1:]))
