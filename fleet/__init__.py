"""Fleet inference on Ray Data: the runtime's estimator over many frames, on one machine or a cluster.

Imports the runtime, calibration, models and cameras; only `siwnet.commands` imports it.
Needs the [fleet] extra (Ray Data); the deployment side never does.
"""
