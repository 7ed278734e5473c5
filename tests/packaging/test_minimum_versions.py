"""deploy/minimum_versions.py turns the base install's lower bounds into the exact pins that
`make test-minimums` installs, and refuses a base dependency without a lower bound."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

REPO = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())
spec = importlib.util.spec_from_file_location("minimum_versions", REPO / "deploy" / "minimum_versions.py")
minimum_versions = importlib.util.module_from_spec(spec)
spec.loader.exec_module(minimum_versions)


def test_every_base_dependency_is_pinned_at_its_lower_bound():
    pins = minimum_versions.minimum_pins(REPO / "pyproject.toml")
    names = {pin.split("==")[0] for pin in pins}
    assert names == {"numpy", "onnxruntime", "opencv-python-headless", "pyyaml", "simplejpeg"}
    text = (REPO / "pyproject.toml").read_text()
    for pin in pins:
        name, version = pin.split("==")
        assert f'"{name}>={version}"' in text
    assert "onnxruntime==1.15" in pins  # the oldest release the version matrix runs


def test_a_dependency_without_a_lower_bound_is_refused(tmp_path):
    pyproject = tmp_path / "pyproject.toml"
    pyproject.write_text('[project]\ndependencies = [\n    "numpy>=1.24.2",\n    "onnxruntime",\n]\n')
    with pytest.raises(ValueError, match=re.escape("'onnxruntime' has no lower bound")):
        minimum_versions.minimum_pins(pyproject)
    assert minimum_versions.main([str(pyproject)]) == 2
