"""The localization chain fed one camera frame at a time (a live car, or a recording read frame by frame).

:class:`~roadpred.localization.localizer.Localizer` reads whole traces (odometry, GNSS) that it
consumes up to each frame time; it never looks ahead of the frame. :class:`StreamingLocalizer`
holds growing traces instead: each :meth:`StreamingLocalizer.step` appends the frame's new
odometry readings and GPS fixes (amortized O(1), capacity doubling) and hands the Localizer the
frame's radar scans, then runs the unchanged chain. Same readings in, the same frames out as a
:class:`Localizer` over the whole traces.

Coupling: besides the public ``odometry`` / ``gnss`` attributes, the Localizer caches the GPS
positions in the local frame at construction (``_gps_xy``); the stream keeps that cache in step. A
public ``Localizer.extend(...)`` would remove this (left to the localization module's owner).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from roadpred.geo import utm_to_local
from roadpred.localization.localizer import LocalizationFrame, Localizer, LocalizerConfig
from roadpred.records.streams import GnssTrace, MapDatabase, OdometryTrace, RadarMount, RadarScan


class _Rows:
    """A growing array of rows (capacity doubling); :meth:`view` is the filled part, no copy."""

    def __init__(self, row_shape: tuple[int, ...], dtype=float) -> None:
        self._data = np.zeros((16, *row_shape), dtype=dtype)
        self._n = 0

    def extend(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=self._data.dtype).reshape(-1, *self._data.shape[1:])
        need = self._n + len(rows)
        if need > len(self._data):
            grown = np.zeros((max(need, 2 * len(self._data)), *self._data.shape[1:]), dtype=self._data.dtype)
            grown[: self._n] = self._data[: self._n]
            self._data = grown
        self._data[self._n : need] = rows
        self._n = need

    def view(self) -> np.ndarray:
        return self._data[: self._n]


class StreamingLocalizer:
    """:class:`Localizer` over traces that grow frame by frame (module docstring).

    Parameters
    ----------
    map_db : MapDatabase
    radar_mount : RadarMount
    utm_origin_easting_m, utm_origin_northing_m : float [m]
    track_width_m, wheelbase_m : float [m]
        Vehicle geometry of the wheel-speed odometry.
    rng : numpy.random.Generator
        Randomness of the particle filter.
    config : LocalizerConfig, optional
    default_gps_sigma_m : float [m]
        Receiver accuracy assumed until a fix states its own (> 0).
    """

    def __init__(self, map_db: MapDatabase, radar_mount: RadarMount, utm_origin_easting_m: float,
                 utm_origin_northing_m: float, track_width_m: float, wheelbase_m: float,
                 rng: np.random.Generator, config: LocalizerConfig | None = None,
                 default_gps_sigma_m: float = 3.0) -> None:
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not np.isfinite(default_gps_sigma_m) or default_gps_sigma_m <= 0.0:
            raise ValueError(f"default_gps_sigma_m must be finite and > 0 m, got {default_gps_sigma_m!r}")
        self.map_db, self.mount, self.rng = map_db, radar_mount, rng
        self.origin = (float(utm_origin_easting_m), float(utm_origin_northing_m))
        self.track_width_m, self.wheelbase_m = float(track_width_m), float(wheelbase_m)
        self.config = config if config is not None else LocalizerConfig()
        self.gps_sigma_m = float(default_gps_sigma_m)
        self._odo_t, self._odo_w, self._odo_yaw = _Rows(()), _Rows((4,)), _Rows(())
        self._gps_t, self._gps_en, self._gps_valid, self._gps_xy = _Rows(()), _Rows((2,)), _Rows((), bool), _Rows((2,))
        self._radar: tuple[RadarScan, ...] = ()
        self._last_odo_t = -np.inf
        self._last_gps_t = -np.inf
        self.localizer: Localizer | None = None

    # ------------------------------------------------------------------------------------ traces
    def _odometry(self) -> OdometryTrace:
        return OdometryTrace(self._odo_t.view(), self._odo_w.view(), self._odo_yaw.view(), self.track_width_m,
                             self.wheelbase_m)

    def _gnss(self) -> GnssTrace:
        en = self._gps_en.view()
        return GnssTrace(self._gps_t.view(), en[:, 0], en[:, 1], self._gps_valid.view(), self.gps_sigma_m)

    def _append_odometry(self, odometry: OdometryTrace) -> None:
        t = np.asarray(odometry.t_s, dtype=float).reshape(-1)
        keep = t > self._last_odo_t  # readings out of order or repeated are not the EKF's to see twice
        if keep.any():
            self._odo_t.extend(t[keep])
            self._odo_w.extend(np.asarray(odometry.wheel_speeds_mps, dtype=float).reshape(-1, 4)[keep])
            self._odo_yaw.extend(np.asarray(odometry.yaw_rate_rps, dtype=float).reshape(-1)[keep])
            self._last_odo_t = float(t[keep][-1])

    def _append_gps(self, fixes: Sequence) -> None:
        for fix in fixes:
            if not np.isfinite(fix.t_s) or fix.t_s <= self._last_gps_t:
                continue  # a repeat of the latest fix (recordings store the latest per frame)
            self._last_gps_t = float(fix.t_s)
            self._gps_t.extend([fix.t_s])
            self._gps_en.extend([[fix.easting_m, fix.northing_m]])
            self._gps_valid.extend([bool(fix.valid)])
            x, y = utm_to_local(fix.easting_m, fix.northing_m, *self.origin)
            self._gps_xy.extend([[float(x), float(y)]])
            if fix.valid and np.isfinite(fix.sigma_m) and fix.sigma_m > 0.0:
                self.gps_sigma_m = float(fix.sigma_m)

    def _scans(self, t0_s: float, t1_s: float) -> tuple[RadarScan, ...]:
        return self._radar

    # ------------------------------------------------------------------------------------- a frame
    def step(self, t_s: float, odometry: OdometryTrace, gps: Sequence = (),
             radar: Sequence[RadarScan] = ()) -> LocalizationFrame:
        """Append one frame's readings and run the chain to camera time ``t_s`` [s].

        ``odometry`` holds the readings since the previous frame, ``gps`` the GPS fixes
        (:class:`~roadpred.records.recording.GpsFix`-like: ``t_s``, ``easting_m``, ``northing_m``, ``valid``,
        ``sigma_m``), ``radar`` the scans since the previous frame.
        """
        self._append_odometry(odometry)
        self._append_gps(gps)
        self._radar = tuple(radar)
        if self.localizer is None:  # built at the first frame: its first odometry time starts the EKF
            self.localizer = Localizer(self._odometry(), self._gnss(), self.map_db, self._scans, self.mount,
                                       self.origin[0], self.origin[1], self.rng, self.config)
        loc = self.localizer
        loc.odometry, loc.gnss = self._odometry(), self._gnss()
        loc._gps_xy = self._gps_xy.view()  # the Localizer's cache of GPS positions (module docstring)
        return loc.step(float(t_s))
