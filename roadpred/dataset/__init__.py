"""Data sets: resumable, checksummed export of simulated sequences (layout in docs/dataset.md)."""
