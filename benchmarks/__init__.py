"""One module per table or figure; each runs as ``python -m benchmarks.<name>``."""
