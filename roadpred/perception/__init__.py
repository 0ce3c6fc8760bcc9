"""roadpred.perception."""
