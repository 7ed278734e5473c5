"""`siwnet fleet` on a local 2-CPU Ray: the rows siwnet-infer writes, for good and bad inputs alike.

Ray starts once for this module (a few seconds on an idle machine); each run starts its
two scoring actors.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # Ray and its actors start in seconds, not milliseconds

ray = pytest.importorskip("ray")
pq = pytest.importorskip("pyarrow.parquet")

from siwnet.batch.results import FIELDS, NUMBER_FIELDS, read_rows  # noqa: E402
from siwnet.commands.fleet import main as fleet_main  # noqa: E402
from siwnet.commands.infer import main as infer_main  # noqa: E402


@pytest.fixture(scope="module")
def local_ray():
    ray.init(address="local", num_cpus=2, log_to_driver=False, include_dashboard=False)
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def frames(repo_root, tmp_path_factory, write_frames):
    """Three example frames and one of each kind of bad input siwnet-infer reports."""
    folder = tmp_path_factory.mktemp("fleet") / "frames"
    folder.mkdir()
    for name in ("000000.jpg", "000003.jpg", "000006.jpg"):
        shutil.copy(repo_root / "examples" / "frames" / name, folder / name)
    data = (folder / "000000.jpg").read_bytes()
    (folder / "cut.jpg").write_bytes(data[: len(data) // 2])
    (folder / "empty.jpg").write_bytes(b"")
    (folder / "notes.png").write_text("not an image")
    (folder / "dir.jpg").mkdir()
    write_frames(folder, 1, name="small")  # another camera's size
    return folder


@pytest.fixture(scope="module")
def infer_csv(frames, tmp_path_factory):
    path = tmp_path_factory.mktemp("infer") / "infer.csv"
    assert infer_main([str(frames), "-o", str(path), "-q", "--workers", "2"]) == 1
    return path


def test_csv_equals_siwnet_infer_and_ray_output_stays_in_its_log(local_ray, frames, infer_csv, tmp_path, capfd):
    out = tmp_path / "fleet.csv"
    assert fleet_main([str(frames), "-o", str(out), "--workers", "2"]) == 1
    # Byte for byte: the same rows, numbers, error reasons and order.
    assert out.read_text() == infer_csv.read_text()
    rows = list(read_rows(out, "csv"))
    assert len(rows) == 8 and sum(row["status"] == "ok" for row in rows) == 3
    assert {row["image"].rsplit("/", 1)[1] for row in rows if row["status"] == "error"} == {
        "cut.jpg",
        "empty.jpg",
        "notes.png",
        "dir.jpg",
        "small.jpg",
    }
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("siwnet fleet: 3 ok, 5 failed;"), err
    log = (tmp_path / "fleet.csv.ray.log").read_text()
    assert "Dataset" in log  # Ray Data's own lines went to the log


def test_parquet_from_globs_manifests_and_uris(local_ray, frames, infer_csv, tmp_path):
    expected = {row["image"]: row for row in read_rows(infer_csv, "csv")}
    manifest = tmp_path / "list.csv"
    manifest.write_text("image,drive\n" + "".join(f"{frames.name}/{n},7\n" for n in ("000003.jpg", "gone.jpg")))
    shutil.copytree(frames, tmp_path / frames.name, symlinks=True)
    copied = tmp_path / frames.name
    out = tmp_path / "fleet.parquet"
    assert (
        fleet_main(
            [
                str(copied / "0000*.jpg"),
                str(manifest),
                f"file://{frames}",
                "-o",
                str(out),
                "--workers",
                "2",
                "--batch",
                "2",
                "-q",
            ]
        )
        == 1
    )

    table = pq.read_table(out)
    assert table.column_names == list(FIELDS)
    rows = table.to_pylist()
    names = [row["image"] for row in rows]
    assert names == sorted(names) and len(names) == len(set(names)) == 3 + 1 + 8
    by_name = {row["image"]: row for row in rows}
    assert by_name[str(copied / "gone.jpg")]["error"] == "file not found"
    for name, want in expected.items():
        for got in (by_name[f"file://{name}"], by_name.get(name.replace(str(frames), str(copied)))):
            if got is None:
                continue  # not matched by the glob nor listed in the manifest
            assert got["status"] == want["status"] and got["error"] == want["error"], name
            for field in NUMBER_FIELDS:
                if want[field]:
                    assert abs(got[field] - float(want[field])) <= 1e-6, (name, field)
                else:
                    assert got[field] is None
    assert sum(row["status"] == "ok" for row in rows) == 3 + 3
    assert np.isfinite([row["friction"] for row in rows if row["status"] == "ok"]).all()


def leftovers(folder) -> list[str]:
    return sorted(str(path) for path in folder.rglob("*") if path.suffix == ".onnx" or "siwnet-fleet" in path.name)


def test_a_run_leaves_no_model_copy_behind_also_when_stopped(frames, tmp_path):
    """The actors' model lives in memory only: nothing in the temporary folder after a run,
    nor after a run stopped by SIGTERM while its actors score."""
    # Ray puts its sockets under TMPDIR too, and a socket path may have at most 107 bytes.
    temp = Path(tempfile.mkdtemp(prefix="sf", dir="/tmp"))
    try:
        check_no_leftovers(frames, tmp_path, temp)
    finally:
        shutil.rmtree(temp, ignore_errors=True)


def check_no_leftovers(frames, tmp_path, temp):
    env = dict(os.environ, TMPDIR=str(temp))
    before = set(Path("/tmp").glob("siwnet-fleet-*"))
    siwnet = str(Path(sys.executable).parent / "siwnet")
    command = [siwnet, "fleet", str(frames), "--workers", "2", "-q"]
    done = subprocess.run(
        command + ["-o", str(tmp_path / "done.csv")], env=env, capture_output=True, text=True, timeout=240
    )
    assert done.returncode == 1, done.stderr  # the folder's bad inputs fail; the good ones are scored
    assert (tmp_path / "done.csv").read_text().count(",ok,") == 3
    assert leftovers(temp) == [] and set(Path("/tmp").glob("siwnet-fleet-*")) == before

    many = tmp_path / "many"
    many.mkdir()
    for index in range(300):
        os.link(frames / "000000.jpg", many / f"{index:04d}.jpg")
    out = tmp_path / "stopped.csv"
    run = subprocess.Popen(
        [siwnet, "fleet", str(many), "--workers", "2", "-q", "-o", str(out)], env=env, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (out.exists() and out.read_text().count("\n") > 1):
        time.sleep(0.2)
    run.send_signal(signal.SIGTERM)
    _, err = run.communicate(timeout=120)
    assert "stopped by signal" in err, err
    assert leftovers(temp) == [] and set(Path("/tmp").glob("siwnet-fleet-*")) == before


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_a_second_run_on_a_locked_output_is_one_line_and_loses_nothing(local_ray, frames, tmp_path, capfd, suffix):
    import os

    from siwnet.batch.output_lock import lock_output

    out = tmp_path / f"fleet{suffix}"
    assert fleet_main([str(frames / "000000.jpg"), "-o", str(out), "-q", "--workers", "1"]) == 0
    written = out.read_bytes()
    capfd.readouterr()
    descriptor, _ = lock_output(out)  # the first run still writing
    try:
        assert fleet_main([str(frames), "-o", str(out), "--workers", "1"]) == 2
    finally:
        os.close(descriptor)
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is being written by another run" in err[0] and "Traceback" not in err[0], err
    assert out.read_bytes() == written


def test_a_device_output_puts_ray_s_log_in_the_temporary_folder(local_ray, frames, capfd):
    import os

    existed = os.path.exists("/dev/null.ray.log")
    assert fleet_main([str(frames / "000000.jpg"), "-o", "/dev/null", "--format", "csv", "--workers", "1"]) == 0
    err = capfd.readouterr().err.strip()
    assert existed or not os.path.exists("/dev/null.ray.log")
    log = err.rsplit("Ray's output in ", 1)[1]
    assert log.startswith(tempfile.gettempdir()) and os.path.basename(log).startswith("siwnet-fleet-")
    os.unlink(log)
