"""`siwnet profile`: per-stage latency of the runtime on pinned cores, one model per worker process."""
