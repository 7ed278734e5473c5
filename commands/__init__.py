"""The command layer: the argument parsing of every console script, one module per command.

The console scripts are `siwnet`, `siwnet-infer` and `siwnet-stream`; main.py starts all
three and dispatches `siwnet COMMAND` to its module, imported only when it is chosen:

- infer.py: `siwnet-infer`, image files and folders to CSV/JSONL rows (siwnet.batch);
- stream.py: `siwnet-stream`, a live camera, stream, video file or watch folder to JSON
  lines, UDP and CAN (siwnet.stream);
- calibrate.py: `siwnet calibrate points|ground|check|preview`, the per-camera calibration file;
- profile.py: `siwnet profile`, per-stage latency on pinned cores (siwnet.profiler);
- evaluate.py: `siwnet eval`, an ONNX model scored on labelled frames;
- synth.py: `siwnet synth`, synthetic winter road frames with grip labels;
- split.py: `siwnet split`, train/val/test CSVs without a drive in two sets;
- fleet.py: `siwnet fleet`, siwnet-infer's rows for many frames on Ray Data (the `[fleet]` extra);
- train.py, train_sigma.py, export.py, import_reference.py: `siwnet train`, `siwnet
  train-sigma`, `siwnet export`, `siwnet import-reference` (the `[train]` extra; without it
  they say so in one line);
- options.py: the options several commands share, declared once so that their spelling,
  defaults and checks agree; the remaining helper modules resolve and check a command's
  model, calibration file and output path;
- contact_sheet.py: `python -m siwnet.commands.contact_sheet`, the example frames beside their BEVs.

Nothing below this package imports it: the libraries take explicit values, and a command
turns arguments into them.
"""
