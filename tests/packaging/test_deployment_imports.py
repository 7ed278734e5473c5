"""The deployment side must import and run with torch and onnx unimportable."""


def test_every_deployment_module_imports_without_torch_or_onnx(run_without_torch):
    result = run_without_torch("""
        import importlib, pkgutil
        import siwnet.runtime, siwnet.calibration, siwnet.labelled, siwnet.synth
        names = []
        for package in (siwnet.runtime, siwnet.calibration, siwnet.labelled, siwnet.synth):
            for info in pkgutil.walk_packages(package.__path__, package.__name__ + '.'):
                importlib.import_module(info.name)
                names.append(info.name)
        assert 'siwnet.runtime.truncnorm' in names, names
        assert not any(n.split('.')[0] in ('torch', 'onnx') for n in sys.modules)
        print(len(names))
    """)
    assert result.returncode == 0, result.stderr
    assert int(result.stdout.strip()) >= 1


def test_training_commands_say_which_extra_is_missing(run_without_torch):
    result = run_without_torch("""
        from siwnet.commands.main import main
        raise SystemExit(main(['export', 'x.pt', '-o', 'y.onnx']))
    """)
    assert result.returncode == 2
    assert "needs the [train] extra" in result.stderr and "Traceback" not in result.stderr
