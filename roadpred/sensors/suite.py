"""All vehicle sensors of one sequence, each on its own seeded stream and rate, on the one clock."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roadpred.rng import component_seeds
from roadpred.sensors.camera import CameraModel
from roadpred.sensors.gnss import GnssErrors, simulate_gnss
from roadpred.sensors.mapdb import MapErrors, build_map_database
from roadpred.sensors.odometry import OdometryErrors, simulate_odometry
from roadpred.sensors.radar import RadarModel
from roadpred.sensors.records import GnssTrace, MapDatabase, OdometryTrace, RadarScan
from roadpred.world.world import World


def camera_of(world: World) -> CameraModel:
    """The scene's NIR camera as the shared camera model."""
    c = world.scene.camera
    return CameraModel.from_hfov(c.hfov_deg, c.width_px, c.height_px, mount_x_m=c.mount_x_m,
                                 mount_height_m=c.mount_height_m, pitch_deg=c.pitch_deg)


@dataclass(eq=False)
class SensorSuite:
    """Sensor outputs of one sequence (estimator-visible: ``odometry``, ``gnss``, ``map_db``, ``camera``,
    and :meth:`radar_scans`) plus the drawn error truth for tests and the bench."""

    world: World
    camera: CameraModel
    odometry: OdometryTrace
    odometry_errors: OdometryErrors
    gnss: GnssTrace
    gnss_errors: GnssErrors
    map_db: MapDatabase
    map_errors: MapErrors
    radar: RadarModel

    def radar_scans(self, t0_s: float, t1_s: float) -> list[RadarScan]:
        """Radar scans with ``t0_s < t <= t1_s``."""
        idx = np.nonzero((self.radar.times_s > t0_s + 1e-9) & (self.radar.times_s <= t1_s + 1e-9))[0]
        return [self.radar.scan(int(i))[0] for i in idx]


def simulate_sensors(world: World) -> SensorSuite:
    """Run every sensor model over ``world`` with the streams of its seed."""
    scene = world.scene
    seeds = component_seeds(world.seed)
    odo, odo_err = simulate_odometry(world, scene.odometry, np.random.default_rng(seeds["odometry"]))
    gnss, gnss_err = simulate_gnss(world, scene.gnss, scene.map, np.random.default_rng(seeds["gnss"]))
    db, map_err = build_map_database(world.road, scene.map, np.random.default_rng(seeds["map"]))
    radar = RadarModel(world, scene.radar, scene.weather, seeds["radar"])
    return SensorSuite(world=world, camera=camera_of(world), odometry=odo, odometry_errors=odo_err, gnss=gnss,
                       gnss_errors=gnss_err, map_db=db, map_errors=map_err, radar=radar)
