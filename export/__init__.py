"""PyTorch -> ONNX (needs the [train] extra): the contract graph, its parity check against
PyTorch, int8 quantisation with its drift check, and the split-conformal sigma scale."""


class ExportError(RuntimeError):
    """The export was refused or its inputs cannot be used; str() says why in one line, with figures."""
