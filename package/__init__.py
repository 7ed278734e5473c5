"""SIWNet: winter road friction with a 90% interval from one windshield camera frame.

The root of the `siwnet` import tree: `__version__`, `python -m siwnet` (__main__.py, the
`siwnet` command), and the few modules that every package may use because they import
the standard library only:

- model_contract.py: the ONNX model contract, defined once for the export and the runtime;
- regular_files.py: files are replaced, and outputs read back, only where they are regular
  files (atomic replace; no device, FIFO or socket);
- text_escape.py: file names and other text written to outputs and terminals escaped, and
  read back exactly;
- stop_signals.py: SIGTERM and SIGINT as an exception in the main thread, so that a run
  ends between two rows.
- onnx_versions.py: a model's IR version and opsets, read from the file without onnx, and
  the onnxruntime releases that open it.

Importing `siwnet` itself loads nothing but the version. The subpackages live in the
top-level folders that pyproject.toml maps to `siwnet.*` (commands, runtime, batch,
profiler, calibration, labelled, training, export, synth, stream, fleet, models, cameras;
the README's layout table says what each holds). This folder is named `package/`, not
`siwnet/`, so that a folder in the repository root never shadows an installed package.
"""

__version__ = "0.1.0"
