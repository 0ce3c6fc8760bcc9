"""Data sets: resumable, checksummed export of simulated sequences (layout in DESIGN.md)."""
