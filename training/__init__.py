"""Training side of SIWNet (needs the [train] extra): the model, checkpoints, data
loading, the paper's two-stage recipe and the import of reference weights."""
