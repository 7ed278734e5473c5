"""A model's IR version and opset, read without onnx, and the refusal of a model too new for
this onnxruntime: one line with the model's versions, this onnxruntime and the release to
upgrade to. Runs on the locked onnxruntime and, in CI, on the oldest declared one."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from siwnet import onnx_versions
from siwnet.models import DEFAULT_INT8_MODEL, DEFAULT_MODEL
from siwnet.runtime.session import OnnxruntimeTooOldError, open_session

RELEASE = onnx_versions.release_of(ort.__version__)
LIMITS = onnx_versions.ONNXRUNTIME_OPENS.get(RELEASE)


def stamped(ir_version: int, model: Path = DEFAULT_MODEL) -> bytes:
    """The model's bytes with another IR version (field 1, the first one an ONNX writer puts down)."""
    data = model.read_bytes()
    assert data[0] == 0x08 and data[1] < 0x80 and ir_version < 0x80  # key of field 1, one-byte varint
    return data[:1] + bytes([ir_version]) + data[2:]


@pytest.mark.parametrize("model", [DEFAULT_MODEL, DEFAULT_INT8_MODEL], ids=["fp32", "int8"])
def test_bundled_models_need_ir_8_and_opset_18_which_onnxruntime_1_15_opens(model):
    versions = onnx_versions.read_versions(model)
    assert (versions.ir_version, versions.opset) == (8, 18)
    assert versions == onnx_versions.read_versions(model.read_bytes())
    assert onnx_versions.oldest_release(versions) == (1, 15)


def test_versions_match_the_onnx_package():
    onnx = pytest.importorskip("onnx")
    proto = onnx.load(str(DEFAULT_INT8_MODEL), load_external_data=False)
    versions = onnx_versions.read_versions(DEFAULT_INT8_MODEL)
    assert versions.ir_version == proto.ir_version
    assert versions.opsets == {o.domain: o.version for o in proto.opset_import}


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"not an onnx model at all\n" * 10,
        DEFAULT_MODEL.read_bytes()[:5000],
        b"\x0a\xff\xff\xff\xff\x0f",
        b"\x08" + b"\xff" * 20,
    ],
)
def test_what_is_not_a_model_is_a_model_file_error(data):
    with pytest.raises(onnx_versions.ModelFileError):
        onnx_versions.read_versions(data)


def test_the_table_only_grows():
    rows = [onnx_versions.ONNXRUNTIME_OPENS[r] for r in sorted(onnx_versions.ONNXRUNTIME_OPENS)]
    assert all(a[0] <= b[0] and a[1] <= b[1] for a, b in itertools.pairwise(rows))
    assert onnx_versions.release_of("1.20.0+cu121") == (1, 20) and onnx_versions.release_of("dev") is None


@pytest.mark.skipif(LIMITS is None, reason=f"onnxruntime {ort.__version__} is not in the table")
def test_this_onnxruntimes_row_holds_and_one_ir_version_more_is_refused_in_one_line():
    newest_ir = LIMITS[0]
    bevs = np.zeros((1, 324, 324, 3), np.uint8)
    assert len(open_session(stamped(newest_ir)).run(None, {"bev": bevs})) == 4  # the table's newest opens
    with pytest.raises(OnnxruntimeTooOldError) as refused:
        open_session(stamped(newest_ir + 1))
    message = str(refused.value)
    assert "\n" not in message and f"IR version {newest_ir + 1}, opset 18" in message
    assert f"onnxruntime {ort.__version__}" in message
    oldest = onnx_versions.oldest_release(onnx_versions.ModelVersions(newest_ir + 1, {"": 18}))
    if oldest is None:
        assert "no onnxruntime release known" in message
    else:
        assert oldest > RELEASE and f"onnxruntime>={oldest[0]}.{oldest[1]}" in message


@pytest.mark.skipif(LIMITS is None, reason=f"onnxruntime {ort.__version__} is not in the table")
def test_siwnet_infer_names_the_release_to_upgrade_to(tmp_path, small_camera_path):
    import cv2

    model = tmp_path / "newer.onnx"
    model.write_bytes(stamped(LIMITS[0] + 1))
    cv2.imwrite(str(tmp_path / "frame.png"), np.full((288, 480, 3), 90, np.uint8))
    result = subprocess.run(
        [
            str(Path(sys.executable).parent / "siwnet-infer"),
            str(tmp_path / "frame.png"),
            "--model",
            str(model),
            "--calib",
            str(small_camera_path),
            "-o",
            str(tmp_path / "o.csv"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert (
        f"{model}: ONNX IR version {LIMITS[0] + 1}, opset 18 is newer than onnxruntime {ort.__version__}"
        in result.stderr
    )


def test_other_load_failures_keep_onnxruntimes_own_message(tmp_path):
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not an onnx model")
    with pytest.raises(Exception) as failed:
        open_session(broken)
    assert not isinstance(failed.value, OnnxruntimeTooOldError)
