"""Scene files: frozen, typed, validated configuration of one simulated sequence.

A scene file (``scenes/*.toml``) has one ``[scene]`` table (name, seed) and optional tables for each
part of the simulation; every key not given takes the default documented here. Loading validates
everything at once: an unknown key, a wrong type or an out-of-range value raises
:class:`~roadpred.errors.ConfigError` with one line naming the file, the key, the bad value and what is
allowed.

The sections live by concept in :mod:`roadpred.scene.road` (layout, markings, roadside, surface,
junctions, weather), :mod:`roadpred.scene.drive` (traffic, ego, driver, body) and
:mod:`roadpred.scene.sensing` (camera, GNSS, odometry, radar, map, calibration, timing); this module
holds the file itself (:class:`SceneConfig`, :func:`load_scene`) and the training mix.

Only the simulation (``roadpred.world``, ``roadpred.sensors``) and the bench read this package. The
estimators never do: the import-linter contract in ``pyproject.toml`` forbids it.

A *mix* file (``[mix]`` plus ``[[variant]]`` tables) describes a training set: several variants, each a
base scene file with overrides and a weight, and a seed range that must not contain the seeds of the
evaluation scenes. :func:`load_mix` loads it; :meth:`MixConfig.draw` picks ``(scene, seed)`` pairs.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from roadpred.config import validate
from roadpred.errors import PATH_NAME_PATTERN, ConfigError
from roadpred.scene.base import PathName, SceneSection
from roadpred.scene.drive import BodyConfig, DriverConfig, EgoConfig, TrafficConfig
from roadpred.scene.road import (
    JunctionPlaceConfig,
    JunctionsConfig,
    MarkingsConfig,
    PieceConfig,
    RoadConfig,
    RoadsideConfig,
    SurfaceConfig,
    WeatherConfig,
)
from roadpred.scene.sensing import (
    CalibrationConfig,
    CameraConfig,
    GnssConfig,
    MapConfig,
    OdometryConfig,
    RadarConfig,
    TimingConfig,
)

#: most simulation ticks one drive may take (road length / ego speed / tick): past this the drive
#: and its dense traffic record grow beyond what one machine finishes in minutes
MAX_DRIVE_TICKS = 250_000


class SceneMeta(SceneSection):
    #: scene name (letters, digits, _ . -, not starting with . or -); names outputs
    name: Annotated[str, Field(min_length=1, max_length=80, pattern=rf"^{PATH_NAME_PATTERN}$")]
    #: world seed: every random draw of the scene derives from it (roadpred/rng.py)
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)]
    #: free text
    description: str = ""


class SceneConfig(SceneSection):
    """One scene: every parameter of one simulated sequence."""

    scene: SceneMeta
    road: RoadConfig = RoadConfig()
    markings: MarkingsConfig = MarkingsConfig()
    roadside: RoadsideConfig = RoadsideConfig()
    surface: SurfaceConfig = SurfaceConfig()
    traffic: TrafficConfig = TrafficConfig()
    ego: EgoConfig = EgoConfig()
    camera: CameraConfig = CameraConfig()
    weather: WeatherConfig = WeatherConfig()
    gnss: GnssConfig = GnssConfig()
    odometry: OdometryConfig = OdometryConfig()
    radar: RadarConfig = RadarConfig()
    map: MapConfig = MapConfig()
    driver: DriverConfig = DriverConfig()
    body: BodyConfig = BodyConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    timing: TimingConfig = TimingConfig()
    junctions: JunctionsConfig = JunctionsConfig()

    @property
    def name(self) -> str:
        return self.scene.name

    @model_validator(mode="after")
    def _check_drive_ticks(self) -> SceneConfig:
        ticks = self.road.length_m / (self.ego.speed_kmh / 3.6) / self.ego.tick_s
        if ticks > MAX_DRIVE_TICKS:
            raise ValueError(
                f"road.length_m = {self.road.length_m:g} at ego.speed_kmh = {self.ego.speed_kmh:g} with ego.tick_s = "
                f"{self.ego.tick_s:g} is a drive of ~{ticks:,.0f} ticks; allowed: at most {MAX_DRIVE_TICKS:,} "
                "(raise ego.tick_s or ego.speed_kmh, or shorten the road)"
            )
        return self

    @property
    def seed(self) -> int:
        return self.scene.seed

    def with_seed(self, seed: int) -> SceneConfig:
        """The same scene under another seed (validated)."""
        data = self.model_dump()
        data["scene"]["seed"] = seed
        return scene_from_dict(data, source="--seed")

    def to_dict(self) -> dict[str, Any]:
        """Plain-data form (JSON-safe except ``inf`` radii), as written into manifests."""
        return self.model_dump(mode="python", exclude_none=True)


#: the scene file's tables, in the order of docs/scenes.md (:mod:`roadpred.config_doc`)
SCENE_SECTIONS = (("scene", SceneMeta), ("road", RoadConfig), ("road.pieces", PieceConfig), ("markings", MarkingsConfig),
                  ("roadside", RoadsideConfig), ("surface", SurfaceConfig), ("traffic", TrafficConfig),
                  ("ego", EgoConfig), ("camera", CameraConfig), ("weather", WeatherConfig), ("gnss", GnssConfig),
                  ("odometry", OdometryConfig), ("radar", RadarConfig), ("map", MapConfig), ("driver", DriverConfig),
                  ("body", BodyConfig), ("calibration", CalibrationConfig), ("timing", TimingConfig),
                  ("junctions", JunctionsConfig), ("junctions.placed", JunctionPlaceConfig))


# --------------------------------------------------------------------------------------------- loading
def scene_from_dict(data: dict[str, Any], source: str = "<scene>") -> SceneConfig:
    """Validate plain data as a scene; errors name ``source``."""
    return validate(SceneConfig, data, source)


def read_toml(path: Path, kind: str = "file") -> dict[str, Any]:
    """Parse a TOML file; a missing, unreadable or malformed file is a one-line :class:`ConfigError`."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {kind}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text {kind} (byte {exc.start} is not UTF-8); expected a TOML file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_scene(path: str | Path) -> SceneConfig:
    """Load and validate a scene file."""
    path = Path(path)
    data = read_toml(path)
    if "mix" in data:
        raise ConfigError(f"{path}: this is a training-mix file ([mix]); a scene file is needed here")
    return scene_from_dict(data, source=str(path))


# ------------------------------------------------------------------------------------------------ mixes
class VariantConfig(SceneSection):
    name: PathName
    #: scene file this variant starts from, relative to the mix file
    base: Annotated[str, Field(min_length=1)]
    #: relative share of the variant's sequences (finite, > 0)
    weight: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    #: tables merged over the base scene (same keys as a scene file, except [scene])
    override: dict[str, dict[str, Any]] = Field(default_factory=dict)


class MixMeta(SceneSection):
    name: PathName
    description: str = ""
    seed_min: Annotated[int, Field(ge=0)]
    seed_max: Annotated[int, Field(ge=0)]

    @model_validator(mode="after")
    def _check(self) -> MixMeta:
        if self.seed_max < self.seed_min:
            raise ValueError(f"seed_max = {self.seed_max} must be >= seed_min = {self.seed_min}")
        return self


class _MixFile(SceneSection):
    mix: MixMeta
    variant: Annotated[tuple[VariantConfig, ...], Field(min_length=1, strict=False)]


class MixConfig(BaseModel):
    """A training mix: resolved variants (validated scenes), weights and a seed range."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    name: str
    seed_min: int
    seed_max: int
    variants: tuple[tuple[str, float, SceneConfig], ...]

    @property
    def probabilities(self) -> np.ndarray:
        w = np.array([v[1] for v in self.variants], dtype=float)
        return w / w.sum()

    def draw(self, n: int, rng: np.random.Generator) -> list[tuple[str, SceneConfig]]:
        """Draw ``n`` (variant name, scene with a fresh seed from the range) pairs.

        Seeds are distinct while ``n`` does not exceed the size of the range.
        """
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        idx = rng.choice(len(self.variants), size=n, p=self.probabilities)
        span = self.seed_max - self.seed_min + 1
        offsets = rng.choice(span, size=n, replace=n > span) if n else np.zeros(0, dtype=np.int64)
        out = []
        for i, off in zip(idx, offsets, strict=True):
            name, _, scene = self.variants[int(i)]
            out.append((name, scene.with_seed(self.seed_min + int(off))))
        return out


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_mix(path: str | Path) -> MixConfig:
    """Load a training-mix file; every variant is validated as a full scene."""
    path = Path(path)
    data = read_toml(path)
    mix = validate(_MixFile, data, str(path))
    variants = []
    for v in mix.variant:
        base_path = (path.parent / v.base).resolve()
        base_data = read_toml(base_path)
        if "scene" in v.override:
            raise ConfigError(f"{path}: variant '{v.name}': override.scene is not allowed (seeds come from the mix)")
        merged = _deep_merge(base_data, v.override)
        merged.setdefault("scene", {})
        merged["scene"] = dict(merged["scene"], name=f"{mix.mix.name}.{v.name}")
        scene = scene_from_dict(merged, source=f"{path} (variant '{v.name}', base {v.base})")
        base_seed = int(base_data.get("scene", {}).get("seed", -1))
        if mix.mix.seed_min <= base_seed <= mix.mix.seed_max:
            raise ConfigError(
                f"{path}: seed range [{mix.mix.seed_min}, {mix.mix.seed_max}] contains the seed {base_seed} of "
                f"{v.base}; training seeds must be disjoint from evaluation seeds"
            )
        variants.append((v.name, v.weight, scene))
    return MixConfig(name=mix.mix.name, seed_min=mix.mix.seed_min, seed_max=mix.mix.seed_max,
                     variants=tuple(variants))
