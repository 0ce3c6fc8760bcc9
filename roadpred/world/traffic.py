"""Traffic through highway-env, and the closed-loop drive of the ego among it.

The generated road becomes a highway-env ``RoadNetwork`` of two lanes, one per direction (ego
direction ``fwd``; ``onc`` reversed), each a polyline lane through the exact lane centre every metre.
Vehicles are highway-env ``IDMVehicle``\\ s (IDM longitudinal, highway-env's lateral controller),
with a curve-aware target speed (``v^2 |kappa| <= 3 m/s^2``), since highway-env's IDM does not slow
for curves by itself. Lane changes (MOBIL) are off: a two-lane rural road has no lane to change to
without overtaking through the oncoming lane, which we do not simulate.

highway-env's frame has y pointing down: world ``(x, y, heading)`` maps to ``(x, -y, -heading)``.
highway-env's polyline lane projects a point by a Python loop over all its samples; our
:class:`FastPolyLane` does the same projection vectorized (nearest sample, then the segment
projection), which keeps a 1 km lane cheap.

VRUs (pedestrians, cyclists) move at constant speed along the verge (not through highway-env, which
has no pedestrian model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from highway_env.road.lane import LineType, PolyLaneFixedWidth
from highway_env.road.road import Road as HeRoad
from highway_env.road.road import RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from scipy.spatial import cKDTree

from roadpred.scene import EgoConfig, TrafficConfig
from roadpred.world.ego import EgoPath, EgoTrace, speed_profile
from roadpred.world.road import Road

AGENT_KINDS = ("car", "truck", "pedestrian", "cyclist")
AGENT_CLASS = {"car": 2, "truck": 2, "pedestrian": 4, "cyclist": 4}
#: rear axle to vehicle centre of the ego [m]
EGO_CENTRE_OFFSET_M = 1.4
EGO_LENGTH_M = 4.7
CURVE_LAT_ACCEL_MPS2 = 3.0
#: an arriving vehicle waits until the lane entry is this clear [m]
MIN_SPAWN_GAP_M = 30.0


class FastPolyLane(PolyLaneFixedWidth):
    """highway-env polyline lane with a vectorized ``local_coordinates`` (same result, O(N) numpy)."""

    def __init__(self, lane_points, width: float, speed_limit: float):
        super().__init__(lane_points, width=width, line_types=(LineType.CONTINUOUS, LineType.STRIPED),
                         speed_limit=speed_limit)
        poses = self.curve.poses
        self._p = np.array([p.position for p in poses], dtype=float)
        self._t = np.array([p.normal for p in poses], dtype=float)
        self._n = np.array([p.orthonormal for p in poses], dtype=float)
        self._s = np.asarray(self.curve.s_samples, dtype=float)[: len(poses)]
        self._tree = cKDTree(self._p)
        self._cache: dict[tuple[float, float], tuple[float, float]] = {}

    def local_coordinates(self, position: np.ndarray) -> tuple[float, float]:
        key = (float(position[0]), float(position[1]))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) > 4096:  # positions change every tick; old entries are dead
                self._cache.clear()
            hit = self._cache[key] = self._project(key)
        return hit

    def _project(self, position: tuple[float, float]) -> tuple[float, float]:
        i = int(self._tree.query(position)[1])
        dx, dy = position[0] - self._p[i, 0], position[1] - self._p[i, 1]
        lon = self._s[i] + dx * self._t[i, 0] + dy * self._t[i, 1]
        lat = dx * self._n[i, 0] + dy * self._n[i, 1]
        return float(lon), float(lat)


class _ScriptedEgo(Vehicle):
    """The ego's stand-in on the highway-env road: its state is set by our drive, never integrated."""

    LENGTH = EGO_LENGTH_M

    def act(self, action=None) -> None:  # noqa: D401 - highway-env API
        self.action = {"steering": 0.0, "acceleration": 0.0}

    def step(self, dt: float) -> None:
        pass


class CurveIDM(IDMVehicle):
    """IDM vehicle whose target speed drops ahead of curves (lateral acceleration limit)."""

    def setup_curve_limit(self, lane_s: np.ndarray, lane_vmax: np.ndarray, desired_mps: float) -> None:
        self._lane_s = lane_s
        self._lane_vmax = lane_vmax
        self.desired_mps = desired_mps

    def act(self, action=None) -> None:
        lon, _ = self.lane.local_coordinates(self.position)
        self.target_speed = float(min(self.desired_mps, np.interp(lon, self._lane_s, self._lane_vmax)))
        super().act(action)


@dataclass(frozen=True)
class AgentParams:
    kind: str
    lane: str  # "fwd", "onc" or "verge"
    spawn_t_s: float
    spawn_s_m: float  # station along the road centreline
    speed_mps: float
    length_m: float
    width_m: float
    height_m: float
    radar_rcs_dbsm: float
    lateral_m: float = 0.0  # VRUs only
    direction: int = 1  # VRUs only: +1 with increasing s


def sample_traffic(cfg: TrafficConfig, ego_cfg: EgoConfig, length_m: float, half_width_m: float,
                   verge_m: float, horizon_s: float, rng: np.random.Generator) -> tuple[AgentParams, ...]:
    """Draw all agents: preceding vehicles, oncoming vehicles (initial and arriving), VRUs."""
    agents: list[AgentParams] = []

    def vehicle(lane: str, t: float, s: float, speed: float) -> AgentParams:
        truck = rng.random() < 0.12
        if truck:
            return AgentParams("truck", lane, t, s, 0.85 * speed, float(rng.uniform(8.0, 12.0)), 2.5,
                               float(rng.uniform(3.2, 3.8)), float(rng.normal(20.0, 3.0)))
        return AgentParams("car", lane, t, s, speed, float(rng.uniform(4.0, 5.0)), float(rng.uniform(1.7, 1.95)),
                           float(rng.uniform(1.4, 1.6)), float(rng.normal(10.0, 3.0)))

    s_ahead = ego_cfg.start_m + 40.0
    for _ in range(cfg.preceding):
        s_ahead += float(rng.uniform(30.0, 110.0))
        v = ego_cfg.speed_kmh / 3.6 * float(rng.uniform(0.85, 1.05))
        agents.append(vehicle("fwd", 0.0, min(s_ahead, length_m - 20.0), v))
    density = cfg.oncoming_per_km / 1000.0
    v_onc = cfg.speed_kmh / 3.6
    if density > 0:
        # initial oncoming vehicles: exponential headways with a 30 m minimum (no overlapping spawns)
        mean_gap = 1.0 / density
        s = ego_cfg.start_m + 30.0 + float(rng.exponential(mean_gap))
        while s < length_m:
            agents.append(vehicle("onc", 0.0, float(s), v_onc * float(rng.uniform(0.85, 1.1))))
            s += MIN_SPAWN_GAP_M + float(rng.exponential(max(1.0, mean_gap - MIN_SPAWN_GAP_M)))
        t = float(rng.exponential(1.0 / (density * v_onc)))
        while t < horizon_s:  # arrivals at the far end: flow = density * speed
            agents.append(vehicle("onc", t, length_m, v_onc * float(rng.uniform(0.85, 1.1))))
            t += float(rng.exponential(1.0 / (density * v_onc)))
    for _ in range(rng.poisson(cfg.vru_per_km * length_m / 1000.0)):
        cyclist = rng.random() < 0.4
        side = -1 if rng.random() < 0.7 else 1
        direction = 1 if rng.random() < 0.5 else -1
        lat = side * (half_width_m + float(rng.uniform(0.4, min(1.5, verge_m - 0.2))))
        if cyclist:
            agents.append(AgentParams("cyclist", "verge", 0.0, float(rng.uniform(0, length_m)), float(rng.uniform(4.0, 7.0)),
                                      1.8, 0.6, 1.75, float(rng.normal(0.0, 2.0)), lat, direction))
        else:
            agents.append(AgentParams("pedestrian", "verge", 0.0, float(rng.uniform(0, length_m)),
                                      float(rng.uniform(1.0, 1.6)), 0.5, 0.5, float(rng.uniform(1.55, 1.9)),
                                      float(rng.normal(-8.0, 2.0)), lat, direction))
    return tuple(agents)


@dataclass(frozen=True, eq=False)
class TrafficTrace:
    """States of all agents at every tick: arrays (T, A); static attributes (A,).

    ``x_m, y_m`` are the agent's centre on the ground (world frame), ``heading_rad`` its direction,
    ``active`` whether it is on the road at that tick.
    """

    kind: np.ndarray  # (A,) index into AGENT_KINDS
    class_id: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    height_m: np.ndarray
    radar_rcs_dbsm: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    heading_rad: np.ndarray
    speed_mps: np.ndarray
    active: np.ndarray
    lane_lateral_m: np.ndarray  # (T, A) offset from the agent's lane centre (vehicles), else 0

    @property
    def n_agents(self) -> int:
        return len(self.kind)


def _lane_points(road: Road, curve: str, reverse: bool) -> tuple[list, np.ndarray, np.ndarray]:
    c = road.centreline
    s = np.arange(0.0, c.length_m + 1e-9, 1.0)
    if s[-1] < c.length_m:
        s = np.append(s, c.length_m)
    pts = road.curve_points(curve, s)
    kap = c.curvature(s)
    if reverse:
        pts, kap = pts[::-1], kap[::-1]
    pts_he = [(float(px), float(-py)) for px, py in pts]
    lane_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    return pts_he, lane_s, np.abs(kap)


def simulate_drive(road: Road, path: EgoPath, sigma_end_m: float, agents: tuple[AgentParams, ...],
                   ego_cfg: EgoConfig, tick_s: float, rng: np.random.Generator) -> tuple[EgoTrace, TrafficTrace]:
    """Run ego and traffic together on one clock until the ego reaches ``sigma_end_m`` on its path."""
    cruise = ego_cfg.speed_kmh / 3.6
    v_prof = speed_profile(path.sigma, path.curvature_1pm, cruise, ego_cfg.max_lateral_accel_mps2,
                           ego_cfg.max_accel_mps2, ego_cfg.max_decel_mps2)
    net = RoadNetwork()
    lanes = {}
    for name, curve, rev in (("fwd", "ego_lane_centre", False), ("onc", "oncoming_lane_centre", True)):
        pts, lane_s, kap = _lane_points(road, curve, rev)
        lane = FastPolyLane(pts, width=road.lane_width_m, speed_limit=60.0)
        vmax = speed_profile(lane_s, kap, 60.0, CURVE_LAT_ACCEL_MPS2, 2.0, 2.5)
        net.add_lane(f"{name}0", f"{name}1", lane)
        lanes[name] = (lane, (f"{name}0", f"{name}1", 0), lane_s, vmax)
    he_road = HeRoad(network=net, vehicles=[], np_random=rng, record_history=False)

    def to_he(x, y):
        return np.array([x, -y], dtype=float)

    # ego stand-in
    x0, y0, h0, _ = path.pose(0.0)
    ego = _ScriptedEgo(he_road, to_he(x0 + EGO_CENTRE_OFFSET_M * np.cos(h0), y0 + EGO_CENTRE_OFFSET_M * np.sin(h0)),
                       heading=-h0, speed=float(v_prof[0]))
    he_road.vehicles.append(ego)

    n_agents = len(agents)
    handles: list[CurveIDM | None] = [None] * n_agents
    spawned = np.zeros(n_agents, bool)
    fwd_lane = lanes["fwd"][0]

    def spawn(i: int, a: AgentParams) -> None:
        lane, index, lane_s, vmax = lanes[a.lane]
        lon = a.spawn_s_m if a.lane == "fwd" else road.length_m - a.spawn_s_m
        pos = lane.position(lon, 0.0)
        v = CurveIDM(he_road, pos, heading=lane.heading_at(lon), speed=a.speed_mps, target_lane_index=index,
                     target_speed=a.speed_mps, enable_lane_change=False)
        v.LENGTH, v.WIDTH = a.length_m, a.width_m
        v.setup_curve_limit(lane_s, vmax, a.speed_mps)
        v.speed = float(min(a.speed_mps, np.interp(lon, lane_s, vmax)))
        he_road.vehicles.append(v)
        handles[i] = v

    vehicles_idx = [i for i, a in enumerate(agents) if a.lane != "verge"]

    def _entry_clear(a: AgentParams) -> bool:
        """Arrivals (spawn_t > 0) enter only with MIN_SPAWN_GAP_M free ahead of and behind them."""
        if a.spawn_t_s <= 0.0:
            return True
        lane = lanes[a.lane][0]
        lon0 = a.spawn_s_m if a.lane == "fwd" else road.length_m - a.spawn_s_m
        for h in he_road.vehicles:
            lon, lat = lane.local_coordinates(h.position)
            if abs(lat) < lane.width and abs(lon - lon0) < MIN_SPAWN_GAP_M:
                return False
        return True
    rows: list[tuple[np.ndarray, ...]] = []  # per tick: agents' x, y, heading, speed, active, lane lateral
    ego_rows: list[tuple[float, float, float, float]] = []  # per tick: t, sigma, v, accel
    sigma, v, t = 0.0, float(v_prof[0]), 0.0
    idm_a, idm_b, idm_T, idm_s0 = ego_cfg.max_accel_mps2, ego_cfg.max_decel_mps2, 1.5, 5.0
    accel = 0.0
    while True:
        ego_rows.append((t, sigma, v, accel))
        # record agents at this tick
        xs, ys, hs, vs, act, lat = (np.zeros(n_agents) for _ in range(6))
        act = np.zeros(n_agents, bool)
        for i in vehicles_idx:
            h = handles[i]
            if h is not None and h in he_road.vehicles:
                xs[i], ys[i] = h.position[0], -h.position[1]
                hs[i], vs[i], act[i] = -h.heading, h.speed, True
                lat[i] = lanes[agents[i].lane][0].local_coordinates(h.position)[1]
        rows.append((xs, ys, hs, vs, act, lat))
        if sigma >= sigma_end_m - 1e-9:
            break
        # spawn and despawn
        for i in vehicles_idx:
            if not spawned[i] and agents[i].spawn_t_s <= t + 1e-9 and _entry_clear(agents[i]):
                spawn(i, agents[i])
                spawned[i] = True
        for i in vehicles_idx:
            h = handles[i]
            if h is not None and h in he_road.vehicles:
                lon = h.lane.local_coordinates(h.position)[0]
                if lon > h.lane.length + 5.0:
                    he_road.vehicles.remove(h)
        # ego longitudinal decision: IDM towards the profile speed, behind the nearest leader
        ego_lon = fwd_lane.local_coordinates(ego.position)[0]
        v0 = float(np.interp(sigma, path.sigma, v_prof))
        free = 1.0 - (v / max(v0, 0.1)) ** 4
        inter = 0.0
        leader = None
        for i in vehicles_idx:
            h = handles[i]
            if agents[i].lane == "fwd" and h is not None and h in he_road.vehicles:
                lon = fwd_lane.local_coordinates(h.position)[0]
                if lon > ego_lon and (leader is None or lon < leader[0]):
                    leader = (lon, h)
        if leader is not None:
            gap = max(0.1, leader[0] - ego_lon - 0.5 * (leader[1].LENGTH + EGO_LENGTH_M))
            s_star = idm_s0 + max(0.0, v * idm_T + v * (v - leader[1].speed) / (2.0 * np.sqrt(idm_a * idm_b)))
            inter = (s_star / gap) ** 2
        accel = float(np.clip(idm_a * (free - inter), -8.0, idm_a))
        # traffic acts on the current state, then everything moves by one tick
        he_road.act()
        he_road.step(tick_s)
        v_next = max(0.0, v + accel * tick_s)
        sigma_next = sigma + 0.5 * (v + v_next) * tick_s  # the last tick may pass sigma_end_m
        v_next = min(v_next, float(np.interp(sigma_next, path.sigma, v_prof)))
        accel = (v_next - v) / tick_s
        sigma, v, t = sigma_next, v_next, t + tick_s
        if v < 0.05 and leader is None:
            raise RuntimeError("ego stopped without a leader; the speed profile is broken")
        xe, ye, he, _ = path.pose(sigma)
        ego.position = to_he(xe + EGO_CENTRE_OFFSET_M * np.cos(he), ye + EGO_CENTRE_OFFSET_M * np.sin(he))
        ego.heading, ego.speed = -float(he), v

    t_arr, sg, spd, acc = (np.array(col, dtype=float) for col in zip(*ego_rows, strict=True))
    t_arr = np.round(t_arr / tick_s) * tick_s
    ex, ey, eh, ek = path.pose(sg)
    s_road = np.interp(sg, path.sigma, path.s_road)
    grade = np.interp(s_road, road.centreline.s, road.centreline.grade)
    acc = np.append(acc[1:], 0.0)  # accel applied during each tick, indexed at its start
    ego_trace = EgoTrace(
        t_s=t_arr, x_m=ex, y_m=ey, z_m=road.centreline.height(s_road), heading_rad=eh,
        pitch_rad=np.arctan(grade), speed_mps=spd, yaw_rate_rps=spd * ek, accel_mps2=acc, sigma_m=sg,
        s_road_m=s_road, lateral_m=np.interp(sg, path.sigma, path.lateral_m),
    )
    x, y, hh, vv, aa, ll = (np.array(col).reshape(len(t_arr), n_agents) for col in zip(*rows, strict=True))
    # VRUs: constant speed along the verge
    for i, a in enumerate(agents):
        if a.lane != "verge":
            continue
        s_t = a.spawn_s_m + a.direction * a.speed_mps * t_arr
        on = (s_t >= 0.0) & (s_t <= road.length_m)
        pts = road.centreline.offset_points(np.full(len(s_t), a.lateral_m), np.clip(s_t, 0, road.length_m))
        x[:, i], y[:, i] = pts[:, 0], pts[:, 1]
        hh[:, i] = road.centreline.heading(np.clip(s_t, 0, road.length_m)) + (0.0 if a.direction > 0 else np.pi)
        vv[:, i], aa[:, i] = a.speed_mps, on
    # drop drawn arrivals that the drive ended before (they never entered the road)
    keep = np.array([a.lane == "verge" or bool(spawned[i]) for i, a in enumerate(agents)], dtype=bool)
    agents = tuple(a for a, k in zip(agents, keep, strict=True) if k)
    x, y, hh, vv, aa, ll = (arr[:, keep] for arr in (x, y, hh, vv, aa, ll))
    traffic = TrafficTrace(
        kind=np.array([AGENT_KINDS.index(a.kind) for a in agents], dtype=np.int64),
        class_id=np.array([AGENT_CLASS[a.kind] for a in agents], dtype=np.int64),
        length_m=np.array([a.length_m for a in agents]), width_m=np.array([a.width_m for a in agents]),
        height_m=np.array([a.height_m for a in agents]), radar_rcs_dbsm=np.array([a.radar_rcs_dbsm for a in agents]),
        x_m=x, y_m=y, heading_rad=hh, speed_mps=vv, active=aa, lane_lateral_m=ll,
    )
    return ego_trace, traffic
