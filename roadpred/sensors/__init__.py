"""roadpred.sensors."""
