"""`siwnet` command: dispatches to one module per subcommand.

A subcommand's module is imported only when it is chosen, so the deployment
commands work on a board without PyTorch, and the training commands say which
extra is missing instead of failing on an import. `siwnet-infer` and `siwnet-stream`
start here too (`infer`, `stream`), so that every console script is guarded from its
first line: an interrupt while the heavy libraries load ends in one line, and a closed
stdout or stderr never lets a later file take its place.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys

from siwnet import __version__

# name -> (module, one-line description, needs the [train] extra)
COMMANDS = {
    "calibrate": ("siwnet.commands.calibrate", "create, check and preview a per-camera calibration file", False),
    "synth": ("siwnet.commands.synth", "draw synthetic winter road frames with grip labels", False),
    "split": ("siwnet.commands.split", "split a labels CSV into train/val/test without leaking groups", False),
    "eval": ("siwnet.commands.evaluate", "evaluate an ONNX model on a labelled CSV (MAE, interval score, CRPS)", False),
    "robustness": (
        "siwnet.commands.robustness",
        "how far the friction moves under camera, encoder and glass corruptions",
        False,
    ),
    "fleet": (
        "siwnet.commands.fleet",
        "siwnet-infer's estimate for many frames on Ray Data, locally or on a cluster",
        False,
    ),
    "profile": ("siwnet.commands.profile", "per-stage latency of the inference path on pinned cores", False),
    "sign": ("siwnet.commands.sign", "sign model and camera files with the fleet's private key (FILE.sig)", False),
    "verify": (
        "siwnet.commands.verify",
        "check a file's signature against trusted public keys: valid or invalid",
        False,
    ),
    "train": ("siwnet.commands.train", "train SIWNet with the paper's two-stage recipe", True),
    "train-sigma": ("siwnet.commands.train_sigma", "retrain the sigma head on a model's frozen backbone", True),
    "export": ("siwnet.commands.export", "export a checkpoint to the ONNX model contract (fp32 or int8)", True),
    "bake": (
        "siwnet.commands.bake",
        "put the camera's warp into the model: one ONNX file, frame in, friction out",
        True,
    ),
    "picture-bands": (
        "siwnet.commands.picture_bands",
        "fit a model's picture-quality bands: wider intervals, or refusals, for hazy and dim pictures",
        True,
    ),
    "import-reference": ("siwnet.commands.import_reference", "convert the reference implementation's .pth files", True),
}

# Commands that need less than the whole [train] extra.
EXTRA_OF = {"bake": "bake", "picture-bands": "bake"}
TRAIN_PACKAGES = {"torch", "onnx", "onnxscript", "onnxruntime.quantization"}


def usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = ["usage: siwnet COMMAND [options]   (siwnet COMMAND --help for its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {description}" for name, (_, description, _) in COMMANDS.items()]
    lines += ["", "Inference on image folders is the separate command `siwnet-infer`."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The `siwnet` console script."""
    return _guarded("siwnet", lambda: _dispatch(sys.argv[1:] if argv is None else argv))


def infer(argv: list[str] | None = None) -> int:
    """The `siwnet-infer` console script (siwnet.commands.infer, imported under the guard)."""
    return _guarded("siwnet-infer", lambda: importlib.import_module("siwnet.commands.infer").main(argv))


def stream(argv: list[str] | None = None) -> int:
    """The `siwnet-stream` console script (siwnet.commands.stream, imported under the guard).

    Its stop signals are blocked before the imports, whose threads (OpenCV's, onnxruntime's)
    would otherwise take a SIGTERM with the default action (siwnet.stream.signals).
    """
    from siwnet.stream.signals import HELD_SIGNALS

    signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    return _guarded("siwnet-stream", lambda: importlib.import_module("siwnet.commands.stream").main(argv))


def _guarded(prog: str, run) -> int:
    """run(), with closed standard streams held by /dev/null, and an interrupt or a closed stdout told in one line.

    A run that is under way handles SIGINT itself (it stops between two rows); this
    covers the time before and after, such as the imports of onnxruntime and OpenCV.
    """
    _hold_closed_streams()
    try:
        code = run()
        if sys.stdout is not None:  # None: stdout was closed (`>&-`)
            sys.stdout.flush()  # so that a closed pipe is met here, not in the interpreter's exit
        return code
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not interrupt the message
        print(f"{prog}: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    except BrokenPipeError:
        # The reader of stdout went away (`siwnet ... | head`): one line, and nothing more to flush at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"{prog}: stdout was closed by its reader, so what followed was not printed", file=sys.stderr)
        return 128 + signal.SIGPIPE


def _hold_closed_streams() -> None:
    """Open /dev/null on file descriptors 0-2 where they are closed (`2>&-`).

    Otherwise the next file opened takes that number, and whatever a library writes to
    stderr lands in a result file. Python leaves sys.stdout None for a closed stdout,
    which siwnet-infer refuses to write results to; a closed stderr gets a null stream,
    since print(file=None) would write to stdout instead.
    """
    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    if sys.stderr is None:
        sys.stderr = open(os.devnull, "w")  # noqa: SIM115 (open for the rest of the process)


def _dispatch(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    if argv[0] == "--version":
        print(f"siwnet {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"siwnet: unknown command {name!r}; run `siwnet --help` for the list", file=sys.stderr)
        return 2
    module_name, _, needs_train = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        missing = (error.name or "").split(".")[0]
        if needs_train and missing in {p.split(".")[0] for p in TRAIN_PACKAGES}:
            extra = EXTRA_OF.get(name, "train")
            install = "pip install 'siwnet[bake]'" if extra == "bake" else "pip install 'siwnet[train]' torch==2.13.0"
            print(
                f"siwnet {name}: needs the [{extra}] extra ({missing} is not installed); install it with: {install}",
                file=sys.stderr,
            )
            return 2
        raise
    return module.main(rest, prog=f"siwnet {name}")
