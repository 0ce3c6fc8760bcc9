"""roadpred.fusion."""
