"""Training side of SIWNet (needs the [train] extra): model, losses, training, ONNX export."""
