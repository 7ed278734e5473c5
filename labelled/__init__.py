"""Labelled data and scoring: labels CSVs, splits, BEVs of a data set, the truncated-normal
math, metrics and the evaluation of an ONNX model.

Needs no PyTorch (numpy, OpenCV and the deployment runtime below it), so `siwnet eval`
and `siwnet split` run on a deployment install; none of it is needed on the vehicle.
The training side imports this package for its data and its likelihood.
"""
