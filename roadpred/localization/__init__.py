"""roadpred.localization."""
