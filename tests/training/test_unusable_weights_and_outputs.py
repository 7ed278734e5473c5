"""Weights that load but cannot be a model, and outputs that cannot be written: one line, exit 2.

`torch.load(weights_only=True)` lets through sparse, meta, complex and NaN tensors; each
crashed the import with a traceback or was exported. A read-only folder, a folder that is
a file and a full disk crashed `import-reference` and `export` the same way.
"""

from __future__ import annotations

import json
import resource
import shutil
import signal
import subprocess
import sys
import textwrap
import warnings

import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from siwnet.commands import export as export_command  # noqa: E402
from siwnet.commands.import_reference import main as import_main  # noqa: E402
from siwnet.export import onnx_export  # noqa: E402
from siwnet.training.checkpoint import Checkpoint, save_checkpoint  # noqa: E402
from siwnet.training.model import SIWNet  # noqa: E402
from siwnet.training.reference import reference_state_dicts  # noqa: E402


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The reference layout of a seeded SIWNet, and its two files."""
    torch.manual_seed(5)
    base, pi = reference_state_dicts(SIWNet().eval())
    folder = tmp_path_factory.mktemp("reference")
    torch.save(base, folder / "base.pth")
    torch.save(pi, folder / "pi.pth")
    return base, folder


def one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    return lines[0]


def with_nan(tensor):
    tensor = tensor.clone()
    tensor.view(-1)[3] = float("nan")
    return tensor


@pytest.mark.parametrize(
    "damage,message",
    [
        (lambda w: w.to_sparse(), "regressor.0.weight is a sparse tensor (torch.sparse_coo)"),
        (lambda w: w.to_sparse_csr(), "regressor.0.weight is a sparse tensor (torch.sparse_csr)"),
        (lambda w: torch.empty(w.shape, device="meta"), "regressor.0.weight is a meta tensor (it holds no data)"),
        (lambda w: w.to(torch.complex64), "regressor.0.weight is torch.complex64; expected torch.float32"),
        (lambda w: w.to(torch.int32), "regressor.0.weight is torch.int32; expected torch.float32"),
        (with_nan, "regressor.0.weight holds non-finite values (NaN or inf)"),
    ],
)
@pytest.mark.slow
def test_tensors_that_cannot_be_weights_are_named_and_nothing_is_written(damage, message, reference, tmp_path, capsys):
    base, folder = reference
    damaged = dict(base)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # sparse CSR support warns that it is in beta
        damaged["regressor.0.weight"] = damage(base["regressor.0.weight"])
    torch.save(damaged, tmp_path / "base.pth")
    out = tmp_path / "out.pt"
    assert import_main(["--base", str(tmp_path / "base.pth"), "--pi", str(folder / "pi.pth"), "-o", str(out)]) == 2
    assert message in one_error_line(capsys)
    assert not out.exists()


def test_a_state_dict_that_is_a_list_is_refused(reference, tmp_path, capsys):
    base, folder = reference
    torch.save(list(base.values()), tmp_path / "list.pth")
    out = tmp_path / "out.pt"
    assert import_main(["--base", str(tmp_path / "list.pth"), "--pi", str(folder / "pi.pth"), "-o", str(out)]) == 2
    assert "expected a state dict (a mapping), found list" in one_error_line(capsys)
    # A siwnet checkpoint whose state_dict entry is a list (it crashed with AttributeError).
    payload = {"format": "siwnet-checkpoint-1", "state_dict": list(base.values()), "mean": [0.4] * 3, "std": [0.1] * 3}
    torch.save(payload, tmp_path / "listed.pt")
    assert export_command.main([str(tmp_path / "listed.pt"), "-o", str(tmp_path / "m.onnx")]) == 2
    assert "the state dict is a list; expected a mapping of names to tensors" in one_error_line(capsys)


@pytest.mark.parametrize(
    "mean,std",
    [((0.4, float("nan"), 0.4), (0.1,) * 3), ((0.4,) * 3, (0.1, float("inf"), 0.1)), ((0.4,) * 3, (0.1, 0.0, 0.1))],
)
@pytest.mark.slow
def test_export_refuses_non_finite_normalisation_and_weights(mean, std, reference, tmp_path, capsys):
    state = {**reference[0], **{"pi_head." + k: v for k, v in torch.load(reference[1] / "pi.pth").items()}}
    save_checkpoint(Checkpoint(state, mean, std), tmp_path / "bad.pt")
    out = tmp_path / "m.onnx"
    assert export_command.main([str(tmp_path / "bad.pt"), "-o", str(out)]) == 2
    assert "mean/std must be three finite numbers each, std > 0" in one_error_line(capsys)
    # Through the API, too (a Checkpoint built in code never passes load_checkpoint).
    with pytest.raises(onnx_export.ExportError, match="mean/std must be three finite numbers"):
        onnx_export.export_onnx(Checkpoint(state, mean, std), out)
    state = dict(state, **{"layer1.0.conv1.weight": with_nan(state["layer1.0.conv1.weight"])})
    save_checkpoint(Checkpoint(state), tmp_path / "nan.pt")
    assert export_command.main([str(tmp_path / "nan.pt"), "-o", str(out)]) == 2
    assert "layer1.0.conv1.weight holds non-finite values" in one_error_line(capsys)
    assert not out.exists()


def test_outputs_under_a_file_are_refused_before_any_work(reference, tmp_path, capsys):
    _, folder = reference
    (tmp_path / "plain").write_text("a file, not a folder\n")
    for out in (tmp_path / "plain" / "out.pt", tmp_path / "plain" / "deeper" / "out.pt"):
        assert import_main(["--base", str(folder / "base.pth"), "--pi", str(folder / "pi.pth"), "-o", str(out)]) == 2
        assert f"cannot write {out}: {tmp_path / 'plain'} is a file, not a folder" in one_error_line(capsys)
        # The export is refused before loading anything: a checkpoint that does not exist is not looked at.
        assert export_command.main([str(tmp_path / "absent.pt"), "-o", str(out.with_suffix(".onnx"))]) == 2
        assert "is a file, not a folder" in one_error_line(capsys)
    assert export_command.main([str(tmp_path / "absent.pt"), "-o", str(tmp_path)]) == 2
    assert "a directory, not a regular file" in one_error_line(capsys)


def test_a_failed_model_write_is_one_line_and_leaves_nothing(tmp_path, monkeypatch, capsys):
    """A model larger than the file size limit: the kernel refuses the write (EFBIG) as a full
    disk refuses it (ENOSPC); the export's real save_model path runs."""
    from onnx import TensorProto, helper

    weights = helper.make_tensor("w", TensorProto.FLOAT, [1 << 19], [0.5] * (1 << 19))  # 2 MB
    graph = helper.make_graph(
        [helper.make_node("Identity", ["w"], ["y"])],
        "big",
        [],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1 << 19])],
        initializer=[weights],
    )
    big = helper.make_model(graph)
    monkeypatch.setattr(export_command, "load_checkpoint", lambda path: None)
    monkeypatch.setattr(
        export_command, "export_onnx", lambda checkpoint, path, *args: onnx_export.save_model(big, path)
    )
    out = tmp_path / "model.onnx"
    out.write_bytes(b"the previous model")
    previous_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, hard))
    try:
        code = export_command.main(["unused.pt", "-o", str(out)])
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, previous_handler)
    assert code == 2
    assert one_error_line(capsys) == f"siwnet export: cannot write {out}: File too large"
    assert out.read_bytes() == b"the previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.onnx"]  # no temporary file left


IMPORT_IN_SMALL_FILESYSTEMS = textwrap.dedent("""
    import contextlib, io, json, subprocess, sys
    from siwnet.commands.import_reference import main
    base, pi, small, readonly = sys.argv[1:5]
    results = {}
    for name, folder in (("full", small), ("read-only", readonly)):
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(["--base", base, "--pi", pi, "-o", folder + "/out.pt"])
        results[name] = [code, err.getvalue()]
    print(json.dumps(results))
""")


@pytest.mark.slow  # a fresh interpreter imports torch
@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
@pytest.mark.slow
def test_a_full_disk_and_a_read_only_folder_give_one_line(reference, tmp_path):
    """Real file systems: a 1 MB tmpfs (the checkpoint needs 20 MB) and a read-only tmpfs, each
    mounted in a private mount namespace of the test's own child process."""
    _, folder = reference
    small, readonly = tmp_path / "small", tmp_path / "readonly"
    small.mkdir()
    readonly.mkdir()
    script = tmp_path / "run.py"
    script.write_text(IMPORT_IN_SMALL_FILESYSTEMS)
    shell = (
        f"mount -t tmpfs -o size=1m tmpfs {small} && mount -t tmpfs -o ro,size=1m tmpfs {readonly} && "
        f"exec {sys.executable} {script} {folder / 'base.pth'} {folder / 'pi.pth'} {small} {readonly}"
    )
    probe = subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs tmpfs {small}"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a mount namespace here: {probe.stderr.decode().strip()}")
    result = subprocess.run(["unshare", "-rm", "sh", "-c", shell], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    results = json.loads(result.stdout.strip().splitlines()[-1])
    code, err = results["full"]
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"siwnet import-reference: cannot write {small}/out.pt: No space left on device")
    code, err = results["read-only"]
    assert code == 2 and err == (
        f"siwnet import-reference: cannot write {readonly}/out.pt: {readonly} is on a read-only file system\n"
    )
