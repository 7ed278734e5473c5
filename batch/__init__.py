"""`siwnet-infer`: image files and folders in, one result row each (CSV or JSONL), with resume,
render, progress, the per-frame time limit and the frame-per-core pipeline."""
