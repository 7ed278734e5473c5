"""PyTorch -> ONNX (needs the [train] extra): the contract graph, its parity check against
PyTorch, int8 quantisation with its drift check, and the sigma-scale recalibration."""
