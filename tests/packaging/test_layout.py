"""The package layout holds: imports go one way, commands sit on top, the contract is defined once."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

REPO = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").is_file())
# folder -> import name, as pyproject.toml maps them
FOLDERS = dict(re.findall(r'"(siwnet[\w.]*)" = "(\w+)"', (REPO / "pyproject.toml").read_text()))
PACKAGES = {folder: name for name, folder in FOLDERS.items()}
# What each package may import of the project, besides itself and the root package (the
# version and the model contract). Commands may import everything.
ALLOWED = {
    "siwnet.calibration": set(),
    "siwnet.runtime": {"siwnet.calibration", "siwnet.models", "siwnet.cameras"},
    "siwnet.labelled": {"siwnet.runtime", "siwnet.calibration"},
    "siwnet.training": {"siwnet.labelled", "siwnet.runtime", "siwnet.calibration"},
    # synth: the int8 gate asks its held-out frames for every road state and lighting synth draws.
    "siwnet.export": {"siwnet.training", "siwnet.labelled", "siwnet.runtime", "siwnet.calibration", "siwnet.synth"},
    "siwnet.synth": {"siwnet.calibration", "siwnet.runtime"},
    # The applications of the core: the siwnet-infer run, the profiler, the live stream, the fleet job.
    "siwnet.batch": {"siwnet.labelled", "siwnet.runtime", "siwnet.calibration"},
    "siwnet.profiler": {"siwnet.runtime", "siwnet.calibration"},
    "siwnet.stream": {"siwnet.runtime", "siwnet.calibration", "siwnet.models", "siwnet.cameras"},
    "siwnet.fleet": {"siwnet.batch", "siwnet.runtime", "siwnet.calibration", "siwnet.models", "siwnet.cameras"},
    # The browser pages: the calibration editor, and the stream's live page (it draws with batch's render).
    "siwnet.web": {"siwnet.batch", "siwnet.stream", "siwnet.runtime", "siwnet.calibration"},
    # Bags, MCAP and DDS: inputs for the folder run and sources and outputs for the stream.
    "siwnet.ros": {"siwnet.batch", "siwnet.stream", "siwnet.runtime", "siwnet.calibration"},
}
CONTRACT = "siwnet.model_contract"
CONTRACT_NAMES = {
    "FORMAT_VERSION",
    "INPUT_NAME",
    "INPUT_SIZE",
    "OUTPUT_NAMES",
    "GRIP_RANGE",
    "CHANNEL_ORDER",
    "DEFAULT_INTERVAL_LEVEL",
    "REQUIRED_METADATA",
}


def modules() -> list[tuple[str, Path]]:
    found = []
    for folder, package in PACKAGES.items():
        for path in sorted((REPO / folder).glob("*.py")):
            name = package if path.stem == "__init__" else f"{package}.{path.stem}"
            found.append((name, path))
    return found


def imported(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in names if name.split(".")[0] == "siwnet"}


def owner(name: str) -> str:
    """The package an imported name belongs to (siwnet.runtime.frames -> siwnet.runtime)."""
    parts = name.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 and ".".join(parts[:2]) in FOLDERS else "siwnet"


def test_every_package_folder_is_mapped_and_checked():
    assert set(ALLOWED) | {"siwnet", "siwnet.commands", "siwnet.models", "siwnet.cameras"} == set(FOLDERS)
    assert any(name == CONTRACT for name, _ in modules())


@pytest.mark.parametrize("name,path", modules(), ids=lambda value: str(value) if isinstance(value, str) else "")
def test_imports_go_one_way(name, path):
    package = owner(name)
    if package in ("siwnet.commands", "siwnet"):
        # The root package's modules (the contract, the trust policy, ...) use only each other,
        # and the command entry points.
        assert package == "siwnet.commands" or all(
            owner(other) == "siwnet" or other in {"siwnet.commands.main", "siwnet.commands.main.main"}
            for other in imported(path)
        ), name
        return
    if package not in ALLOWED:
        return
    wrong = sorted(
        other
        for other in imported(path)
        if owner(other) not in {package, "siwnet"} | ALLOWED[package] or other.startswith("siwnet.commands")
    )
    assert not wrong, f"{name} imports {wrong}: libraries import downwards only, and never a command"


def test_the_contract_is_defined_in_one_module_only():
    offenders = []
    for name, path in modules():
        if name == CONTRACT:
            continue
        tree = ast.parse(path.read_text())
        for node in tree.body:
            targets = (
                node.targets
                if isinstance(node, ast.Assign)
                else [node.target]
                if isinstance(node, ast.AnnAssign)
                else []
            )
            for target in targets:
                for leaf in ast.walk(target):
                    if isinstance(leaf, ast.Name) and leaf.id in CONTRACT_NAMES:
                        offenders.append(f"{name}: {leaf.id}")
        for leaf in ast.walk(tree):
            if (
                isinstance(leaf, ast.Constant)
                and isinstance(leaf.value, str)
                and re.fullmatch(
                    r"siwnet\.(format|input_size|channel_order|mean|std|interval_level|sigma_scale|grip_range|"
                    r"quantization|weights_sha256|trained_on)",
                    leaf.value,
                )
            ):
                offenders.append(f"{name}: metadata key {leaf.value!r}")
    assert not offenders, f"contract constants outside {CONTRACT}: {offenders}"


def test_the_contract_module_imports_nothing_of_the_project():
    path = dict(modules())[CONTRACT]
    assert imported(path) == set()
