"""`siwnet import-reference`: the reference implementation's two state dicts."""

import os
import stat
import subprocess
import sys

import pytest

torch = pytest.importorskip("torch")

from siwnet.commands.import_reference import main as import_main  # noqa: E402
from siwnet.regular_files import NotARegularFileError  # noqa: E402
from siwnet.training.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from siwnet.training.model import SIWNet  # noqa: E402
from siwnet.training.reference import import_reference, reference_state_dicts  # noqa: E402


@pytest.fixture
def reference_files(tmp_path):
    torch.manual_seed(5)
    model = SIWNet().eval()
    base, pi = reference_state_dicts(model)
    assert "regressor.0.weight" in base and "layer2.0.downsample.1.running_var" in base
    assert sorted(pi) == ["net.0.bias", "net.0.weight", "net.2.bias", "net.2.weight", "net.4.bias", "net.4.weight"]
    torch.save(base, tmp_path / "run_base.pth")
    torch.save(pi, tmp_path / "run_pi.pth")
    return model, tmp_path / "run_base.pth", tmp_path / "run_pi.pth"


def run_import(base, pi, out):
    return import_main(["--base", str(base), "--pi", str(pi), "-o", str(out)])


@pytest.mark.slow
def test_imported_model_equals_a_forward_pass_with_those_weights(reference_files, tmp_path):
    model, base, pi = reference_files
    out = tmp_path / "imported.pt"
    assert run_import(base, pi, out) == 0
    imported = load_checkpoint(out).model()
    x = torch.randn(2, 3, 324, 324)
    with torch.no_grad():
        for a, b in zip(model(x), imported(x)):
            assert torch.equal(a, b)


@pytest.mark.parametrize(
    "damage,expected",
    [
        (lambda base, pi: base.pop("layer3.0.conv2.weight"), "missing keys: layer3.0.conv2.weight"),
        (lambda base, pi: pi.update({"net.6.weight": torch.zeros(1)}), "unexpected keys: net.6.weight"),
        (
            lambda base, pi: base.update({"regressor.0.weight": torch.zeros(1, 256)}),
            "regressor.0.weight (1, 256) != (1, 512)",
        ),
    ],
)
@pytest.mark.slow
def test_bad_keys_are_named_in_one_line_and_nothing_is_written(reference_files, tmp_path, capsys, damage, expected):
    _, base_path, pi_path = reference_files
    base, pi = torch.load(base_path, weights_only=True), torch.load(pi_path, weights_only=True)
    damage(base, pi)
    torch.save(base, base_path)
    torch.save(pi, pi_path)
    out = tmp_path / "out.pt"
    assert run_import(base_path, pi_path, out) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expected in err
    assert not out.exists()


class RunsCode:
    def __reduce__(self):
        return (exec, ("open(__import__('os').environ['SIWNET_PWNED'], 'w').write('ran')",))


@pytest.mark.slow
def test_malicious_pickle_is_refused_without_running(reference_files, tmp_path, monkeypatch):
    _, base, pi = reference_files
    marker = tmp_path / "pwned"
    monkeypatch.setenv("SIWNET_PWNED", str(marker))
    torch.save({"conv1.weight": RunsCode()}, base)
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "siwnet",
            "import-reference",
            "--base",
            str(base),
            "--pi",
            str(pi),
            "-o",
            str(tmp_path / "out.pt"),
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "refused without running it" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not marker.exists() and not (tmp_path / "out.pt").exists()


def test_a_pickled_module_or_a_non_tensor_entry_is_refused(reference_files, tmp_path, capsys):
    model, base, pi = reference_files
    torch.save(model, base)  # a whole nn.Module, not a state dict
    assert run_import(base, pi, tmp_path / "out.pt") == 2
    assert "refused" in capsys.readouterr().err
    torch.save({**torch.load(pi, weights_only=True), "note": "hello"}, pi)
    torch.save(reference_state_dicts(model)[0], base)
    assert run_import(base, pi, tmp_path / "out.pt") == 2
    assert "not tensors: note" in capsys.readouterr().err


def test_output_that_is_a_fifo_is_refused_before_any_work_and_stays_a_fifo(reference_files, tmp_path, capsys):
    _, base, pi = reference_files
    fifo = tmp_path / "imported.pt"
    os.mkfifo(fifo)
    assert run_import(base, pi, fifo) == 2
    err = capsys.readouterr().err
    assert "FIFO" in err and "not a regular file" in err and err.count("\n") == 1
    with pytest.raises(NotARegularFileError):  # the checkpoint writer itself refuses too (siwnet train)
        save_checkpoint(import_reference(str(base), str(pi), "test"), fifo)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode) and sorted(os.listdir(tmp_path)) == [
        "imported.pt",
        "run_base.pth",
        "run_pi.pth",
    ]
