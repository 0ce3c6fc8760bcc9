"""roadpred.world."""
