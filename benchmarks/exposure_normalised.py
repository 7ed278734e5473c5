"""Study: SIWNet whose input picture is divided by its own mean brightness.

A camera's exposure is close to one gain on every pixel; divided by its own mean, the BEV
the network sees is the same under any gain (up to the pixels it saturates). This runs
`siwnet train` or `siwnet export` in this process with that division in front of
SIWNet's backbone; the exported graph holds it, so `siwnet eval` and `siwnet robustness`
run the model as any other. Not a product feature: benchmarks/README.md, "The picture
divided by its own brightness", says what it gains and what it costs.

    python benchmarks/exposure_normalised.py train --config demo_model/train.yaml ...
    python benchmarks/exposure_normalised.py export RUN/siwnet.pt --conformal-set ...
"""

from __future__ import annotations

import copy
import sys

import torch

from siwnet.commands.main import main
from siwnet.export import onnx_export
from siwnet.training import model

# The bundled model's training-set mean and spread (RGB, [0, 1] pixels): the study trains on
# the same frames, and the division works in pixel units, so it undoes this normalisation first.
MEAN = torch.tensor([0.53403196, 0.54280211, 0.55974797]).view(1, 3, 1, 1)
STD = torch.tensor([0.19287017, 0.19941925, 0.20820834]).view(1, 3, 1, 1)
LEVEL = float(MEAN.mean())  # every picture is brought to the training set's mean level
MIN_LEVEL = 0.02  # a black picture stays black instead of dividing by zero
plain_features = model.SIWNet.features


def normalised_features(self, x):
    pixels = x * STD + MEAN
    level = pixels.mean(dim=(1, 2, 3), keepdim=True).clamp_min(MIN_LEVEL)
    return plain_features(self, (pixels * (LEVEL / level) - MEAN) / STD)


class RgbNetwork(torch.nn.Module):
    """The export's Network part with the channels put back in RGB order for the per-channel
    constants above, instead of the stem's weights reordered."""

    def __init__(self, siwnet: model.SIWNet):
        super().__init__()
        self.model = copy.deepcopy(siwnet).eval()

    def forward(self, x):
        friction, sigma, _ = self.model(x.flip(1))
        return friction, sigma


model.SIWNet.features = normalised_features
onnx_export.Network = RgbNetwork
# The mean over 315,000 pixels is summed in another order by onnxruntime, and the division
# carries that rounding into every pixel: friction differs from PyTorch by 5e-5 on the parity
# images, against the plain model's 1e-5.
onnx_export.POINT_TOLERANCE, onnx_export.BOUND_TOLERANCE = 2e-4, 4e-4

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
