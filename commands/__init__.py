"""The command layer: every argparse `main` of `siwnet` and `siwnet-infer`, one module per command.

Nothing below this package imports it: the libraries (runtime, calibration, labelled,
training, export, synth) take explicit values, and a command turns arguments into them.
"""
