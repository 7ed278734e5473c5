"""Write a hash-pinned lock of the deployment side's dependencies for amd64 and arm64 boards.

    python3 deploy/write_lock.py -o requirements/deploy.lock
    python3 deploy/write_lock.py --pin onnxruntime==1.26.0 --arch aarch64 -o requirements/arm64-smoke.lock

(`make lock` runs both, with the comments that say what each lock is for.)

The versions are the ones installed in the running Python (the environment the tests
pass in); their own requirements are pinned to the installed versions too. For every
pin, pip must find a CPython 3.11 manylinux wheel for each architecture asked for,
otherwise the lock is not written: an image that builds on one architecture only is
no deployment image. Each wheel's sha256 goes into the lock, so that
`pip install --require-hashes` installs exactly these files on either architecture.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import subprocess
import sys
import tempfile
import textwrap
from importlib import metadata
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parent.parent
PYTHON_VERSION = "3.11"
# Older manylinux tags too: PyYAML and protobuf still publish manylinux2014 wheels only.
PLATFORMS = {
    arch: [f"manylinux_2_28_{arch}", f"manylinux_2_17_{arch}", f"manylinux2014_{arch}"]
    for arch in ("x86_64", "aarch64")
}
WHEEL_NAME = re.compile(r"^(?P<name>[^-]+)-(?P<version>[^-]+)-.+\.whl$")


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def runtime_requirements() -> list[str]:
    """The base install's dependency names, from pyproject.toml."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return [canonical(re.split(r"[<>=!~;\[ ]", spec, maxsplit=1)[0]) for spec in project["dependencies"]]


def installed_constraints(skip: set[str]) -> str:
    """`name==version` of every distribution installed here, except the ones in skip."""
    lines = set()
    for dist in metadata.distributions():
        name = canonical(dist.metadata["Name"] or "")
        if name and name not in skip and name != "siwnet":
            lines.add(f"{name}=={dist.version}")
    return "\n".join(sorted(lines)) + "\n"


def download(pins: list[str], constraints: Path, arch: str, folder: Path) -> dict[str, tuple[str, Path]]:
    """pip resolves and downloads the wheels for one architecture: name -> (version, file)."""
    platforms = [arg for tag in PLATFORMS[arch] for arg in ("--platform", tag)]
    command = [
        sys.executable,
        "-m",
        "pip",
        "download",
        "--quiet",
        "--only-binary=:all:",
        *platforms,
        "--python-version",
        PYTHON_VERSION,
        "--implementation",
        "cp",
        "--constraint",
        str(constraints),
        "--dest",
        str(folder),
        *pins,
    ]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(
            f"write_lock: no complete set of CPython {PYTHON_VERSION} {arch} wheels for "
            f"{' '.join(pins)}:\n{result.stderr.strip()}"
        )
    found = {}
    for wheel in sorted(folder.glob("*.whl")):
        match = WHEEL_NAME.match(wheel.name)
        found[canonical(match["name"])] = (match["version"], wheel)
    return found


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def lock_text(resolved: dict[str, dict[str, tuple[str, Path]]], header: list[str]) -> str:
    names = sorted(next(iter(resolved.values())))
    lines = [f"# {line}".rstrip() for line in header] + [""]
    for name in names:
        version = {found[name][0] for found in resolved.values()}.pop()
        hashes = sorted({sha256(found[name][1]) for found in resolved.values()})
        lines.append(f"{name}=={version} \\")
        lines += [f"    --hash=sha256:{h}" + (" \\" if i < len(hashes) - 1 else "") for i, h in enumerate(hashes)]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="write_lock", description=__doc__.split("\n\n")[0])
    parser.add_argument("-o", "--output", type=Path, default=REPO / "requirements" / "deploy.lock")
    parser.add_argument(
        "--pin",
        action="append",
        default=[],
        metavar="NAME==VERSION",
        help="use this version instead of the installed one",
    )
    parser.add_argument(
        "--arch", action="append", choices=sorted(PLATFORMS), help="architectures the lock must cover (default: all)"
    )
    parser.add_argument(
        "--package",
        action="append",
        metavar="NAME",
        help="lock these installed packages instead of pyproject.toml's dependencies",
    )
    parser.add_argument("--why", default="", help="a comment line for the lock's header")
    args = parser.parse_args(argv)

    overrides = {canonical(pin.split("==")[0]): pin for pin in args.pin}
    names = [canonical(name) for name in args.package] if args.package else runtime_requirements()
    pins = [overrides.get(name) or f"{name}=={metadata.version(name)}" for name in names]
    pins += [pin for name, pin in overrides.items() if pin not in pins]
    arches = args.arch or sorted(PLATFORMS)
    with tempfile.TemporaryDirectory() as tmp:
        constraints = Path(tmp) / "installed.txt"
        constraints.write_text(installed_constraints(skip=set(overrides)))
        resolved = {arch: download(pins, constraints, arch, Path(tmp) / arch) for arch in arches}
        versions = {arch: {name: version for name, (version, _) in found.items()} for arch, found in resolved.items()}
        if len({tuple(sorted(v.items())) for v in versions.values()}) != 1:
            raise SystemExit(f"write_lock: the architectures resolved different versions: {versions}")
        shown = args.output.resolve()
        shown = shown.relative_to(REPO) if shown.is_relative_to(REPO) else shown
        command = " ".join(
            [
                "python3 deploy/write_lock.py",
                *(f"--pin {p}" for p in args.pin),
                *(f"--arch {a}" for a in args.arch or []),
                *(f"--package {p}" for p in args.package or []),
                f"-o {shown}",
            ]
        )
        header = [
            f"{'Build tools' if args.package else 'Deployment-side dependencies'}, "
            f"hash-pinned for CPython {PYTHON_VERSION} on " + " and ".join(f"manylinux {a}" for a in arches) + ".",
            f"Written by `make lock`: {command}",
            *textwrap.wrap(args.why, 88),
        ]
        text = lock_text(resolved, header)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text)
    print(
        f"write_lock: {args.output}: {', '.join(f'{n}=={v}' for n, v in sorted(next(iter(versions.values())).items()))}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
