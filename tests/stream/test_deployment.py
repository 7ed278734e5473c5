"""The stream on a board: no torch or onnx, python-can optional, the systemd unit runs a valid command."""

import shlex

from siwnet.commands.stream import build_parser


def test_the_stream_imports_without_torch_onnx_or_python_can(run_without_torch):
    result = run_without_torch("""
        import importlib, pkgutil, sys
        class BlockCan:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('can', 'cantools'):
                    raise ImportError(f'{name} is blocked in this test', name=name)
        sys.meta_path.insert(0, BlockCan())
        import siwnet.stream
        for info in pkgutil.walk_packages(siwnet.stream.__path__, 'siwnet.stream.'):
            importlib.import_module(info.name)
        import siwnet.commands.stream
        from siwnet.stream.can_output import CanOutput, OutputError
        try:
            CanOutput('can0')
        except OutputError as error:
            print(error)
        assert not any(n.split('.')[0] in ('torch', 'onnx', 'can') for n in sys.modules)
    """)
    assert result.returncode == 0, result.stderr
    assert "CAN output needs python-can" in result.stdout and "pip install 'siwnet[can]'" in result.stdout


def test_the_systemd_unit_runs_the_stream_with_options_it_has(repo_root):
    unit = (repo_root / "deploy" / "siwnet-stream.service").read_text()
    settings = {}
    for line in unit.replace("\\\n", " ").splitlines():
        key, _, value = line.partition("=")
        if value and not line.startswith("#"):
            settings[key.strip()] = value.strip()
    command = shlex.split(settings["ExecStart"])
    assert command[0].endswith("/bin/siwnet-stream")
    arguments = build_parser().parse_args(command[1:])  # exits (fails the test) on an unknown option
    assert arguments.source == "/dev/video0" and arguments.rate == 10
    assert settings["Restart"] == "on-failure" and settings["RestartPreventExitStatus"] == "2"
    assert settings["KillSignal"] == "SIGTERM" and "CPUAffinity" in settings
