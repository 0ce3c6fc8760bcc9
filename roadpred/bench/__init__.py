"""roadpred.bench."""
