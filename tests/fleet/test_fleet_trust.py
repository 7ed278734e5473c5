"""`siwnet fleet` under a trust policy: the driver refuses what siwnet-infer refuses, before Ray starts,
and each actor checks the model and camera file it was sent again before its session opens."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("model_signing")
ray = pytest.importorskip("ray")

from siwnet.commands.fleet import main as fleet_main  # noqa: E402
from siwnet.fleet.job import run_fleet  # noqa: E402
from siwnet.fleet.scoring import FrameScorer  # noqa: E402
from siwnet.trust import TrustPolicy, UntrustedFileError, read_signed  # noqa: E402


@pytest.fixture
def signed(tmp_path, repo_root, signing_key, sign_files):
    private, _ = signing_key()
    model, camera = tmp_path / "siwnet-demo.onnx", tmp_path / "camera.yaml"
    shutil.copy(repo_root / "models" / "siwnet-demo.onnx", model)
    shutil.copy(repo_root / "examples" / "camera.yaml", camera)
    sign_files(model, camera, key=private)
    frames = tmp_path / "frames"
    frames.mkdir()
    for name in ("000000.jpg", "000003.jpg"):
        shutil.copy(repo_root / "examples" / "frames" / name, frames / name)
    return model, camera, frames


def test_the_driver_refuses_an_unsigned_camera_before_ray(signed, signing_key, tmp_path):
    model, camera, frames = signed
    (tmp_path / "camera.yaml.sig").unlink()
    out = tmp_path / "out.csv"
    code = (
        "import sys; from siwnet.commands.fleet import main; rc = main(sys.argv[1:]); "
        "print('ray' in sys.modules); sys.exit(rc)"
    )
    result = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            str(frames),
            "--model",
            str(model),
            "--calib",
            str(camera),
            "--trusted-key",
            str(signing_key()[1]),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and result.stdout.strip() == "False"
    assert result.stderr.strip().splitlines() == [
        f"siwnet fleet: {camera}: camera file has no signature "
        "(camera.yaml.sig missing); sign it with `siwnet sign` or run a "
        "signed one"
    ]
    assert not out.exists()


def test_an_actor_refuses_what_changed_on_its_way(signed, signing_key):
    model, camera, _ = signed
    policy = TrustPolicy.from_files([signing_key()[1]])
    signed_model, signed_camera = read_signed(model), read_signed(camera)
    FrameScorer(signed_model, signed_camera, trust=policy)  # as sent: accepted
    changed = dataclasses.replace(signed_model, data=signed_model.data + b"\0")
    with pytest.raises(UntrustedFileError, match="model was changed after signing"):
        FrameScorer(changed, signed_camera, trust=policy)
    with pytest.raises(UntrustedFileError, match="camera file has no signature"):
        FrameScorer(signed_model, dataclasses.replace(signed_camera, signature=None), trust=policy)
    with pytest.raises(UntrustedFileError, match="without its signature"):
        FrameScorer(signed_model.data, signed_camera, trust=policy)


@pytest.mark.slow
def test_signed_files_score_on_ray_and_actors_refuse_as_the_driver_does(signed, signing_key, tmp_path, capfd):
    model, camera, frames = signed
    public = signing_key()[1]
    out = tmp_path / "fleet.csv"
    assert (
        fleet_main(
            [
                str(frames),
                "--model",
                str(model),
                "--calib",
                str(camera),
                "--trusted-key",
                str(public),
                "-o",
                str(out),
                "--workers",
                "1",
                "-q",
            ]
        )
        == 0
    )
    rows = out.read_text().splitlines()
    assert len(rows) == 3 and all(",ok," in row for row in rows[1:])
    # Past the driver (here: straight to the job), a model changed on its way fails on the actor.
    ray.init(address="local", num_cpus=1, log_to_driver=False, include_dashboard=False)
    try:
        written = []
        changed = dataclasses.replace(read_signed(model), data=read_signed(model).data + b"\0")
        summary = run_fleet(
            [(str(path), str(path)) for path in sorted(frames.iterdir())],
            changed,
            read_signed(camera),
            written.append,
            workers=1,
            trust=TrustPolicy.from_files([public]),
        )
    finally:
        ray.shutdown()
    assert summary.ok == 0 and summary.failed == 2
    assert all(row.status == "error" and "changed after signing" in row.error for row in written), written
