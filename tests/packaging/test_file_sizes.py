"""Package files stay small, one concern each: at most 400 lines (tests, benchmarks, docs and examples aside)."""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MAX_LINES = 400
OUTSIDE_PACKAGES = ("tests/", "benchmarks/", "docs/", "examples/")


def package_files() -> list[str]:
    try:
        listed = subprocess.run(
            ["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the repository's files are the ones git lists")
    return [name for name in listed if not name.startswith(OUTSIDE_PACKAGES) and (ROOT / name).is_file()]


def test_no_package_file_is_over_400_lines():
    files = package_files()
    assert "runtime/estimator.py" in files and "stream/sources.py" in files  # the listing holds the packages
    lines = {name: len((ROOT / name).read_text(encoding="utf-8").splitlines()) for name in files}
    too_long = {name: count for name, count in lines.items() if count > MAX_LINES}
    assert not too_long, f"split these by concern, at most {MAX_LINES} lines each: {too_long}"
