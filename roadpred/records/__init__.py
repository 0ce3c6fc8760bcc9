"""The seam between the simulator and the estimators: what a car's software reads.

The records of the sensor streams (:mod:`~roadpred.records.streams`: odometry, radar scans, GNSS fixes,
the map database), the camera model and its calibration files (:mod:`~roadpred.records.camera`,
:mod:`~roadpred.records.calib`) and the reading of a recorded data set
(:mod:`~roadpred.records.recording`, with the file checks of :mod:`~roadpred.records.checks`).
The estimators (localization, perception, fusion, the pipeline) import only this package and their own
layers; the simulator (``roadpred.world``, ``roadpred.sensors``) writes these records. The import
contracts in ``pyproject.toml`` hold both to it.
"""
