"""All vehicle sensors of one sequence, each on its own seeded stream and rate, on the one clock.

The suite holds both sides of each error source: what the estimators see (the *nominal* camera,
the readings with their bus stamps) and the truth (:attr:`SensorSuite.camera_actual`, the drawn
:class:`CalibrationErrors` and :class:`TimingErrors`, the frames' true exposure times
``world.frame_times_s``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.records.camera import CameraModel
from roadpred.records.streams import GnssTrace, MapDatabase, OdometryTrace, RadarScan
from roadpred.rng import component_seeds
from roadpred.sensors.calibration import (
    CalibrationErrors,
    apply_calibration_errors,
    sample_calibration_errors,
)
from roadpred.sensors.gnss import GnssErrors, simulate_gnss
from roadpred.sensors.mapdb import MapErrors, build_map_database
from roadpred.sensors.odometry import OdometryErrors, simulate_odometry
from roadpred.sensors.radar import RadarModel
from roadpred.sensors.timing import TimingErrors, sensor_stamps
from roadpred.world.world import World


def camera_of(world: World) -> CameraModel:
    """The scene's NIR camera as the shared camera model: the *nominal* calibration (calib.json)."""
    c = world.scene.camera
    return CameraModel.from_hfov(c.hfov_deg, c.width_px, c.height_px, mount_x_m=c.mount_x_m,
                                 mount_height_m=c.mount_height_m, pitch_deg=c.pitch_deg)


def calibration_errors_of(world: World) -> CalibrationErrors:
    """The camera's extrinsic error of this sequence, from the seed's ``"calibration"`` stream."""
    rng = np.random.default_rng(component_seeds(world.seed)["calibration"])
    return sample_calibration_errors(world.scene.calibration, rng)


def actual_camera_of(world: World) -> CameraModel:
    """The camera as actually mounted: the nominal one plus :func:`calibration_errors_of` (the
    renderer's camera; never the estimators')."""
    return apply_calibration_errors(camera_of(world), calibration_errors_of(world))


def frame_stamps_of(world: World) -> tuple[np.ndarray, float]:
    """``(stamps (F,) [s], latency [s])``: each camera frame's bus stamp, after its exposure mid-point
    ``world.frame_times_s`` by the camera latency and jitter (:mod:`roadpred.sensors.timing`)."""
    return sensor_stamps(world.scene.timing, world.seed, "camera", np.asarray(world.frame_times_s, dtype=float))


@dataclass(eq=False)
class SensorSuite:
    """Sensor outputs of one sequence (estimator-visible: ``odometry``, ``gnss``, ``map_db``, ``camera``,
    ``frame_stamps_s`` and :meth:`radar_scans`) plus the drawn error truth for tests and the bench
    (``camera_actual``, ``calibration_errors``, ``timing_errors`` and the ``*_errors`` records)."""

    world: World
    camera: CameraModel
    odometry: OdometryTrace
    odometry_errors: OdometryErrors
    gnss: GnssTrace
    gnss_errors: GnssErrors
    map_db: MapDatabase
    map_errors: MapErrors
    radar: RadarModel
    camera_actual: CameraModel
    calibration_errors: CalibrationErrors
    frame_stamps_s: np.ndarray
    timing_errors: TimingErrors

    def radar_scans(self, t0_s: float, t1_s: float) -> list[RadarScan]:
        """Radar scans whose bus stamp lies in ``t0_s < t <= t1_s``."""
        stamps = self.radar.stamps_s
        idx = np.nonzero((stamps > t0_s + 1e-9) & (stamps <= t1_s + 1e-9))[0]
        return [self.radar.scan(int(i))[0] for i in idx]


def simulate_sensors(world: World) -> SensorSuite:
    """Run every sensor model over ``world`` with the streams of its seed."""
    scene = world.scene
    seeds = component_seeds(world.seed)
    odo, odo_err = simulate_odometry(world, scene.odometry, np.random.default_rng(seeds["odometry"]), scene.timing)
    gnss, gnss_err = simulate_gnss(world, scene.gnss, scene.map, np.random.default_rng(seeds["gnss"]), scene.timing)
    db, map_err = build_map_database(world.road, scene.map, np.random.default_rng(seeds["map"]),
                                     world.junctions)
    radar = RadarModel(world, scene.radar, scene.weather, seeds["radar"], scene.timing)
    frames, cam_latency = frame_stamps_of(world)
    timing = TimingErrors(camera_latency_s=cam_latency, odometry_latency_s=odo_err.latency_s,
                          radar_latency_s=radar.latency_s, gnss_latency_s=gnss_err.latency_s)
    calib = calibration_errors_of(world)
    nominal = camera_of(world)
    return SensorSuite(world=world, camera=nominal, odometry=odo, odometry_errors=odo_err, gnss=gnss,
                       gnss_errors=gnss_err, map_db=db, map_errors=map_err, radar=radar,
                       camera_actual=apply_calibration_errors(nominal, calib), calibration_errors=calib,
                       frame_stamps_s=frames, timing_errors=timing)
