"""Traffic through highway-env, and the closed-loop drive of the ego among it.

The generated road becomes a highway-env ``RoadNetwork`` of two lanes, one per direction
(:mod:`roadpred.world.he_network`: polyline lanes with O(1) projection, y pointing down in
highway-env's frame). Vehicles are highway-env ``IDMVehicle``\\ s (IDM longitudinal, highway-env's
lateral controller), with a curve-aware target speed (``v^2 |kappa| <= 3 m/s^2``), since
highway-env's IDM does not slow for curves by itself. Lane changes (MOBIL) are off: a two-lane rural
road has no lane to change to without overtaking through the oncoming lane, which we do not simulate.
Nothing read every tick scans the road: tables given to ``np.interp`` are contiguous and writable
(numpy copies any other table on every call), and the trace has columns only for agents that entered
the road.

VRUs (pedestrians, cyclists) move at constant speed along the verge (not through highway-env, which
has no pedestrian model).
"""

from __future__ import annotations

import bisect
import heapq
from array import array
from dataclasses import dataclass

import numpy as np
from highway_env import utils
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from roadpred.scene.drive import EgoConfig, TrafficConfig
from roadpred.world.ego import EgoPath, EgoTrace, speed_profile
from roadpred.world.he_network import IndexedRoad, LaneInfo, build_lanes, to_he
from roadpred.world.road import Road

AGENT_KINDS = ("car", "truck", "pedestrian", "cyclist")
AGENT_CLASS = {"car": 2, "truck": 2, "pedestrian": 4, "cyclist": 4}
#: rear axle to vehicle centre of the ego [m]
EGO_CENTRE_OFFSET_M = 1.4
EGO_LENGTH_M = 4.7
#: an arriving vehicle waits until the lane entry is this clear [m]
MIN_SPAWN_GAP_M = 30.0


class _ScriptedEgo(Vehicle):
    """The ego's stand-in on the highway-env road: its state is set by our drive, never integrated."""

    LENGTH = EGO_LENGTH_M

    def act(self, action=None) -> None:  # noqa: D401 - highway-env API
        self.action = {"steering": 0.0, "acceleration": 0.0}

    def step(self, dt: float) -> None:
        pass


def _clip(x: float, lo: float, hi: float) -> float:
    """``np.clip`` of one number (the same value, NaN included, without numpy's per-call cost)."""
    return min(max(x, lo), hi)


class CurveIDM(IDMVehicle):
    """IDM vehicle whose target speed drops ahead of curves (lateral acceleration limit).

    ``act``, ``steering_control`` and ``acceleration`` are highway-env's own (IDMVehicle,
    ControlledVehicle, lane changes off), operation for operation, with ``np.clip`` of single numbers
    replaced by :func:`_clip`, which gives the same numbers at a fraction of the cost.
    """

    def setup_curve_limit(self, lane_s: np.ndarray, lane_vmax: np.ndarray, desired_mps: float) -> None:
        self._lane_s = lane_s
        self._lane_vmax = lane_vmax
        self.desired_mps = desired_mps

    def act(self, action=None) -> None:
        lon, _ = self.lane.local_coordinates(self.position)
        self.target_speed = float(min(self.desired_mps, np.interp(lon, self._lane_s, self._lane_vmax)))
        if self.crashed:
            return
        self.follow_road()
        if self.enable_lane_change:
            self.change_lane_policy()
        steering = _clip(self.steering_control(self.target_lane_index), -self.MAX_STEERING_ANGLE,
                         self.MAX_STEERING_ANGLE)
        front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.lane_index)
        accel = self.acceleration(ego_vehicle=self, front_vehicle=front_vehicle, rear_vehicle=rear_vehicle)
        if self.lane_index != self.target_lane_index:
            front_vehicle, rear_vehicle = self.road.neighbour_vehicles(self, self.target_lane_index)
            accel = min(accel, self.acceleration(ego_vehicle=self, front_vehicle=front_vehicle,
                                                 rear_vehicle=rear_vehicle))
        Vehicle.act(self, {"steering": steering, "acceleration": _clip(accel, -self.ACC_MAX, self.ACC_MAX)})

    def steering_control(self, target_lane_index) -> float:
        target_lane = self.road.network.get_lane(target_lane_index)
        lane_coords = target_lane.local_coordinates(self.position)
        lane_future_heading = target_lane.heading_at(lane_coords[0] + self.speed * self.TAU_PURSUIT)
        lateral_speed_command = -self.KP_LATERAL * lane_coords[1]
        heading_command = np.arcsin(_clip(lateral_speed_command / utils.not_zero(self.speed), -1, 1))
        heading_ref = lane_future_heading + _clip(heading_command, -np.pi / 4, np.pi / 4)
        heading_rate_command = self.KP_HEADING * utils.wrap_to_pi(heading_ref - self.heading)
        slip_angle = np.arcsin(_clip(self.LENGTH / 2 / utils.not_zero(self.speed) * heading_rate_command, -1, 1))
        steering_angle = np.arctan(2 * np.tan(slip_angle))
        return float(_clip(steering_angle, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))

    def acceleration(self, ego_vehicle, front_vehicle=None, rear_vehicle=None) -> float:
        if not ego_vehicle or not isinstance(ego_vehicle, Vehicle):
            return 0
        ego_target_speed = getattr(ego_vehicle, "target_speed", 0)
        if ego_vehicle.lane and ego_vehicle.lane.speed_limit is not None:
            ego_target_speed = _clip(ego_target_speed, 0, ego_vehicle.lane.speed_limit)
        acceleration = self.COMFORT_ACC_MAX * (
            1 - np.power(max(ego_vehicle.speed, 0) / abs(utils.not_zero(ego_target_speed)), self.DELTA))
        if front_vehicle:
            d = ego_vehicle.lane_distance_to(front_vehicle)
            acceleration -= self.COMFORT_ACC_MAX * np.power(
                self.desired_gap(ego_vehicle, front_vehicle) / utils.not_zero(d), 2)
        return acceleration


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


#: oncoming vehicles are simulated only from this far ahead of the ego (road stations) [m]; farther
#: ahead they move kinematically at their desired speed and enter when they come this close
WINDOW_AHEAD_M = 1000.0
#: oncoming vehicles that have passed the ego by this much leave the simulation [m]
WINDOW_BEHIND_M = 1000.0


class _TrafficSim:
    """The agents on the highway-env road: window, spawns, despawns, the ego's leader, the record.

    Cost per tick is O(n log n) in the ``n`` vehicles inside the window around the ego (at most
    ``(WINDOW_AHEAD_M + WINDOW_BEHIND_M) * density`` oncoming ones plus the preceding ones), not in all
    agents of the drive, so a drive costs O(road length).
    """

    def __init__(self, road: Road, agents: tuple[AgentParams, ...], he_road: IndexedRoad,
                 lanes: dict[str, LaneInfo], cruise_mps: float):
        self.road, self.agents, self.he_road, self.lanes = road, agents, he_road, lanes
        self.cruise_mps = cruise_mps
        self.handles: dict[int, CurveIDM] = {}
        self.alive: list[int] = []  # agent indices on the road, ascending
        self.spawned = np.zeros(len(agents), bool)
        self.entry_lon: dict[int, float] = {}  # due vehicles inside the window: where they wait to enter
        self.late: set[int] = set()  # entered the window after their spawn time (moved kinematically)
        self.queue = [(a.spawn_t_s, i) for i, a in enumerate(agents) if a.lane != "verge"]
        heapq.heapify(self.queue)
        self.due: list[int] = []  # ascending agent indices whose spawn time has come
        self.rec_i, self.rec_k = array("q"), array("q")
        self.rec_v = array("d")  # per record: x, y, heading, speed, lane lateral
        self.max_vehicles = 0

    def _lon0(self, a: AgentParams) -> float:
        return a.spawn_s_m if a.lane == "fwd" else self.road.length_m - a.spawn_s_m

    def _entry_clear(self, i: int, lon0: float) -> bool:
        """Arrivals (spawn_t > 0) and late entries need MIN_SPAWN_GAP_M free ahead of and behind them."""
        a = self.agents[i]
        if a.spawn_t_s <= 0.0 and i not in self.late:
            return True
        lane = self.lanes[a.lane].lane
        for h in self.he_road.vehicles:
            lon, lat = lane.local_coordinates(h.position)
            if abs(lat) < lane.width and abs(lon - lon0) < MIN_SPAWN_GAP_M:
                return False
        return True

    def _entry_point(self, i: int, t: float, s_ego: float) -> float | None:
        """Lane coordinate where due vehicle ``i`` waits to enter, or None while outside the window.

        Outside the window a vehicle moves at its desired speed from its spawn point; one that drove
        off the road that way is dropped (``nan``).
        """
        if i in self.entry_lon:
            return self.entry_lon[i]
        a = self.agents[i]
        info = self.lanes[a.lane]
        lon = self._lon0(a)
        if a.lane == "onc":
            if info.station_of(lon) - s_ego > WINDOW_AHEAD_M:
                self.late.add(i)
            if i in self.late:
                lon = lon + a.speed_mps * (t - a.spawn_t_s)
                if lon > info.lane.length + 5.0:
                    return float("nan")
                gap = info.station_of(lon) - s_ego
                if gap > WINDOW_AHEAD_M:
                    # closing speed <= 1.1 * own speed (lane vs station) + the ego's cruise speed
                    heapq.heappush(self.queue, (t + (gap - WINDOW_AHEAD_M) / (1.1 * a.speed_mps + self.cruise_mps), i))
                    return None
        self.entry_lon[i] = lon
        return lon

    def spawn_due(self, t: float, s_ego: float) -> None:
        """Enter every due vehicle inside the window whose entry is clear, in agent order."""
        while self.queue and self.queue[0][0] <= t + 1e-9:
            bisect.insort(self.due, heapq.heappop(self.queue)[1])
        for i in list(self.due):
            lon = self._entry_point(i, t, s_ego)
            if lon is None or lon != lon:  # outside the window (re-queued) or gone
                self.due.remove(i)
                continue
            if self._entry_clear(i, lon):
                self._spawn(i, lon)
                self.due.remove(i)

    def _spawn(self, i: int, lon: float) -> None:
        a = self.agents[i]
        info = self.lanes[a.lane]
        lane = info.lane
        v = CurveIDM(self.he_road, lane.position(lon, 0.0), heading=lane.heading_at(lon), speed=a.speed_mps,
                     target_lane_index=info.index, target_speed=a.speed_mps, enable_lane_change=False)
        v.LENGTH, v.WIDTH = a.length_m, a.width_m
        v.setup_curve_limit(info.lane_s, info.vmax, a.speed_mps)
        v.speed = float(min(a.speed_mps, np.interp(lon, info.lane_s, info.vmax)))
        self.he_road.vehicles.append(v)
        self.handles[i] = v
        self.spawned[i] = True
        bisect.insort(self.alive, i)

    def despawn(self, s_ego: float) -> None:
        """Remove vehicles past their lane's end, and oncoming ones far behind the ego."""
        onc = self.lanes["onc"]
        for i in list(self.alive):
            h = self.handles[i]
            gone = h.lane.local_coordinates(h.position)[0] > h.lane.length + 5.0
            if not gone and self.agents[i].lane == "onc":
                gone = onc.station_of(onc.lane.local_coordinates(h.position)[0]) < s_ego - WINDOW_BEHIND_M
            if gone:
                self.he_road.vehicles.remove(h)
                self.alive.remove(i)

    def leader(self, ego_lon: float) -> tuple[float, CurveIDM] | None:
        """The nearest preceding vehicle ahead of the ego: (its fwd-lane coordinate [m], vehicle)."""
        fwd = self.lanes["fwd"].lane
        best = None
        for i in self.alive:
            if self.agents[i].lane == "fwd":
                lon = fwd.local_coordinates(self.handles[i].position)[0]
                if lon > ego_lon and (best is None or lon < best[0]):
                    best = (lon, self.handles[i])
        return best

    def record(self, k: int) -> None:
        """Store the state of every vehicle on the road at tick ``k``."""
        for i in self.alive:
            h = self.handles[i]
            lat = self.lanes[self.agents[i].lane].lane.local_coordinates(h.position)[1]
            self.rec_i.append(i)
            self.rec_k.append(k)
            self.rec_v.extend((h.position[0], -h.position[1], -h.heading, h.speed, lat))

    def dense(self, n_ticks: int, column: np.ndarray) -> tuple[np.ndarray, ...]:
        """The record as (T, C) arrays x, y, heading, speed, active, lane lateral (zeros where off).

        ``column`` (A,) maps agent indices to columns; only agents that entered the road have one
        (the others were never recorded), so the arrays grow with the kept agents, not all drawn ones.
        """
        n = int(column.max()) + 1 if len(column) else 0
        out = [np.zeros((n_ticks, n)) for _ in range(4)] + [np.zeros((n_ticks, n), bool), np.zeros((n_ticks, n))]
        k = np.frombuffer(self.rec_k, dtype=np.int64)
        i = column[np.frombuffer(self.rec_i, dtype=np.int64)]
        vals = np.frombuffer(self.rec_v, dtype=np.float64).reshape(-1, 5)
        for arr, col in zip((out[0], out[1], out[2], out[3], out[5]), vals.T, strict=True):
            arr[k, i] = col
        out[4][k, i] = True
        return tuple(out)


def simulate_drive(road: Road, path: EgoPath, sigma_end_m: float, agents: tuple[AgentParams, ...],
                   ego_cfg: EgoConfig, tick_s: float, rng: np.random.Generator,
                   stats: dict | None = None) -> tuple[EgoTrace, TrafficTrace]:
    """Run ego and traffic together on one clock until the ego reaches ``sigma_end_m`` on its path.

    ``stats``, when given, receives the work done: ``ticks``, ``vehicle_steps``, ``neighbour_entries``,
    ``collision_pairs`` and ``max_vehicles`` (most vehicles on the road at one tick, the ego included).
    """
    cruise = ego_cfg.speed_kmh / 3.6
    v_prof = speed_profile(path.sigma, path.curvature_1pm, cruise, ego_cfg.max_lateral_accel_mps2,
                           ego_cfg.max_accel_mps2, ego_cfg.max_decel_mps2)
    net, lanes = build_lanes(road)
    he_road = IndexedRoad(network=net, vehicles=[], np_random=rng, record_history=False)
    x0, y0, h0, _ = path.pose(0.0)
    ego = _ScriptedEgo(he_road, to_he(x0 + EGO_CENTRE_OFFSET_M * np.cos(h0), y0 + EGO_CENTRE_OFFSET_M * np.sin(h0)),
                       heading=-h0, speed=float(v_prof[0]))
    he_road.vehicles.append(ego)
    sim = _TrafficSim(road, agents, he_road, lanes, cruise)
    ego_rows = _drive(sim, ego, path, v_prof, sigma_end_m, ego_cfg, tick_s)
    if stats is not None:
        stats.update(he_road.stats, ticks=len(ego_rows), max_vehicles=sim.max_vehicles)
    ego_trace = _ego_trace(road, path, ego_rows, tick_s)
    return ego_trace, _traffic_trace(road, agents, sim, ego_trace.t_s)



def _drive(sim: _TrafficSim, ego: _ScriptedEgo, path: EgoPath, v_prof: np.ndarray, sigma_end_m: float,
           ego_cfg: EgoConfig, tick_s: float) -> list[tuple[float, float, float, float]]:
    """The closed loop; returns the ego's (t [s], sigma [m], v [m/s], accel [m/s^2]) at every tick."""
    he_road, fwd_lane = sim.he_road, sim.lanes["fwd"].lane
    ego_rows: list[tuple[float, float, float, float]] = []
    sigma, v, t = 0.0, float(v_prof[0]), 0.0
    idm_a, idm_b, idm_T, idm_s0 = ego_cfg.max_accel_mps2, ego_cfg.max_decel_mps2, 1.5, 5.0
    accel = 0.0
    sim.max_vehicles = len(he_road.vehicles)
    while True:
        ego_rows.append((t, sigma, v, accel))
        sim.record(len(ego_rows) - 1)
        if sigma >= sigma_end_m - 1e-9:
            break
        s_ego = float(path.at("s_road", sigma))
        sim.spawn_due(t, s_ego)
        sim.despawn(s_ego)
        sim.max_vehicles = max(sim.max_vehicles, len(he_road.vehicles))
        # ego longitudinal decision: IDM towards the profile speed, behind the nearest leader
        ego_lon = fwd_lane.local_coordinates(ego.position)[0]
        v0 = float(path.interp(sigma, v_prof))
        free = 1.0 - (v / max(v0, 0.1)) ** 4
        inter = 0.0
        leader = sim.leader(ego_lon)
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
        v_next = min(v_next, float(path.interp(sigma_next, v_prof)))
        accel = (v_next - v) / tick_s
        sigma, v, t = sigma_next, v_next, t + tick_s
        if v < 0.05 and leader is None:
            raise RuntimeError("ego stopped without a leader; the speed profile is broken")
        xe, ye, he, _ = path.pose(sigma)
        ego.position = to_he(xe + EGO_CENTRE_OFFSET_M * np.cos(he), ye + EGO_CENTRE_OFFSET_M * np.sin(he))
        ego.heading, ego.speed = -float(he), v
    return ego_rows


def _ego_trace(road: Road, path: EgoPath, ego_rows: list, tick_s: float) -> EgoTrace:
    t_arr, sg, spd, acc = (np.array(col, dtype=float) for col in zip(*ego_rows, strict=True))
    t_arr = np.round(t_arr / tick_s) * tick_s
    ex, ey, eh, ek = path.pose(sg)
    s_road = np.interp(sg, path.sigma, path.s_road)
    grade = np.interp(s_road, road.centreline.s, road.centreline.grade)
    acc = np.append(acc[1:], 0.0)  # accel applied during each tick, indexed at its start
    return EgoTrace(
        t_s=t_arr, x_m=ex, y_m=ey, z_m=road.centreline.height(s_road), heading_rad=eh,
        pitch_rad=-np.arctan(grade), speed_mps=spd, yaw_rate_rps=spd * ek, accel_mps2=acc, sigma_m=sg,
        s_road_m=s_road, lateral_m=np.interp(sg, path.sigma, path.lateral_m),
        roll_rad=np.zeros_like(t_arr), heave_m=np.zeros_like(t_arr),
    )


def _traffic_trace(road: Road, agents: tuple[AgentParams, ...], sim: _TrafficSim, t_arr: np.ndarray) -> TrafficTrace:
    # drop drawn arrivals that the drive ended before (they never entered the road)
    keep = np.array([a.lane == "verge" or bool(sim.spawned[i]) for i, a in enumerate(agents)], dtype=bool)
    column = np.cumsum(keep) - 1
    x, y, hh, vv, aa, ll = sim.dense(len(t_arr), column)
    # VRUs: constant speed along the verge
    for i, a in enumerate(agents):
        if a.lane != "verge":
            continue
        c = column[i]
        s_t = a.spawn_s_m + a.direction * a.speed_mps * t_arr
        on = (s_t >= 0.0) & (s_t <= road.length_m)
        pts = road.centreline.offset_points(np.full(len(s_t), a.lateral_m), np.clip(s_t, 0, road.length_m))
        x[:, c], y[:, c] = pts[:, 0], pts[:, 1]
        hh[:, c] = road.centreline.heading(np.clip(s_t, 0, road.length_m)) + (0.0 if a.direction > 0 else np.pi)
        vv[:, c], aa[:, c] = a.speed_mps, on
    agents = tuple(a for a, k in zip(agents, keep, strict=True) if k)
    return TrafficTrace(
        kind=np.array([AGENT_KINDS.index(a.kind) for a in agents], dtype=np.int64),
        class_id=np.array([AGENT_CLASS[a.kind] for a in agents], dtype=np.int64),
        length_m=np.array([a.length_m for a in agents]), width_m=np.array([a.width_m for a in agents]),
        height_m=np.array([a.height_m for a in agents]), radar_rcs_dbsm=np.array([a.radar_rcs_dbsm for a in agents]),
        x_m=x, y_m=y, heading_rad=hh, speed_mps=vv, active=aa, lane_lateral_m=ll,
    )
