"""Study: SIWNet with its input picture changed before the backbone, in one of two ways.

- `brightness`: the picture divided by its own mean brightness. A camera's exposure is
  close to one gain on every pixel, so the BEV the network sees is the same under any gain
  (up to the pixels it saturates).
- `grey`: the picture's luma (ITU-R 601) in all three channels. JPEG moves a frame's
  colour by a level or two, and the bundled model's friction moves with the colour, not the
  luma (benchmarks/README.md); a network that sees no colour cannot follow it.

This runs `siwnet train` or `siwnet export` in this process with the variant in front of
SIWNet's backbone; the exported graph holds it, so `siwnet eval` and `siwnet robustness`
run the model as any other. Not a product feature: benchmarks/README.md, "The input
picture changed before the network", says what each gains and what it costs.

    python benchmarks/input_variants.py VARIANT train --config demo_model/train.yaml ...
    python benchmarks/input_variants.py VARIANT export RUN/siwnet.pt --conformal-set ...
"""

from __future__ import annotations

import copy
import sys

import torch

from siwnet.commands.main import main
from siwnet.export import onnx_export
from siwnet.training import model

# The bundled model's training-set mean and spread (RGB, [0, 1] pixels): the study trains on
# the same frames, and both variants work in pixel units, so they undo this normalisation first.
MEAN = torch.tensor([0.53403196, 0.54280211, 0.55974797]).view(1, 3, 1, 1)
STD = torch.tensor([0.19287017, 0.19941925, 0.20820834]).view(1, 3, 1, 1)
LEVEL = float(MEAN.mean())  # `brightness`: every picture is brought to the training set's mean level
MIN_LEVEL = 0.02  # a black picture stays black instead of dividing by zero
LUMA = torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)  # RGB weights
plain_features = model.SIWNet.features


def by_brightness(pixels: torch.Tensor) -> torch.Tensor:
    level = pixels.mean(dim=(1, 2, 3), keepdim=True).clamp_min(MIN_LEVEL)
    return pixels * (LEVEL / level)


def grey(pixels: torch.Tensor) -> torch.Tensor:
    return (pixels * LUMA).sum(dim=1, keepdim=True).expand(-1, 3, -1, -1)


VARIANTS = {"brightness": by_brightness, "grey": grey}


class RgbNetwork(torch.nn.Module):
    """The export's Network part with the channels put back in RGB order for the per-channel
    constants above, instead of the stem's weights reordered."""

    def __init__(self, siwnet: model.SIWNet):
        super().__init__()
        self.model = copy.deepcopy(siwnet).eval()

    def forward(self, x):
        friction, sigma, _ = self.model(x.flip(1))
        return friction, sigma


def use(variant: str) -> None:
    change = VARIANTS[variant]

    def features(self, x):
        return plain_features(self, (change(x * STD + MEAN) - MEAN) / STD)

    model.SIWNet.features = features
    onnx_export.Network = RgbNetwork
    if variant == "brightness":
        # The mean over 315,000 pixels is summed in another order by onnxruntime, and the division
        # carries that rounding into every pixel: friction differs from PyTorch by 5e-5 on the
        # parity images, against the plain model's 1e-5.
        onnx_export.POINT_TOLERANCE, onnx_export.BOUND_TOLERANCE = 2e-4, 4e-4


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in VARIANTS:
        sys.exit(f"usage: python benchmarks/input_variants.py {{{','.join(VARIANTS)}}} train|export ...")
    use(sys.argv[1])
    sys.exit(main(sys.argv[2:]))
