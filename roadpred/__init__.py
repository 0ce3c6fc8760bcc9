"""roadpred: a test bench for camera-based road-course prediction at night.

Reproduces Limmer et al., "Robust Deep-Learning-Based Road-Prediction for Augmented Reality Navigation
Systems" (ITSC 2016) on synthetic data with exact ground truth. See README.md and docs/api.md.

The public API (imported lazily: ``import roadpred`` loads neither torch nor the renderer; it registers
the Gymnasium environment ``roadpred/RuralNight-v0``):

* scenes and data sets: :func:`load_scene`, :func:`generate` (simulate and write a data set),
  :func:`sequence_info_from_dataset` / :func:`frames_from_dataset` (open one as a recording),
  :class:`RoadpredDataset` (its images and labels for training, torch);
* the pipeline: :class:`RoadCoursePipeline`, :class:`PipelineConfig`, :func:`run_dataset` (what
  ``roadpred run`` does), :func:`load_model` (the shipped default model without a path);
* the bench: :func:`load_suite` (a file, or a shipped suite by name via :func:`resolve_suite`) and
  :func:`run_suite`;
* :func:`data_path`: a file shipped in the package (``"scenes/A_regular.toml"``, ``"bench/tiny.toml"``);
* :class:`RoadpredError`: every user mistake, with a one-line message.
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

try:
    __version__ = version("roadpred")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

#: public name -> the module it lives in (imported on first use)
_LAZY = {
    "load_scene": "roadpred.scene",
    "generate": "roadpred.dataset.generate",
    "sequence_info_from_dataset": "roadpred.records.recording",
    "frames_from_dataset": "roadpred.records.recording",
    "RoadpredDataset": "roadpred.perception.data",
    "RoadCoursePipeline": "roadpred.pipeline",
    "PipelineConfig": "roadpred.pipeline",
    "run_dataset": "roadpred.run",
    "load_model": "roadpred.perception.modelfile",
    "load_suite": "roadpred.bench.suite",
    "run_suite": "roadpred.bench.runner",
    "resolve_suite": "roadpred.resources",
    "data_path": "roadpred.resources",
    "RoadpredError": "roadpred.errors",
}

__all__ = ["PipelineConfig", "RoadCoursePipeline", "RoadpredDataset", "RoadpredError", "__version__", "data_path",
           "frames_from_dataset", "generate", "load_model", "load_scene", "load_suite", "resolve_suite", "run_dataset",
           "run_suite", "sequence_info_from_dataset"]

if TYPE_CHECKING:  # for type checkers and IDEs; at run time the names load on first use
    from roadpred.bench.runner import run_suite
    from roadpred.bench.suite import load_suite
    from roadpred.dataset.generate import generate
    from roadpred.errors import RoadpredError
    from roadpred.perception.data import RoadpredDataset
    from roadpred.perception.modelfile import load_model
    from roadpred.pipeline import PipelineConfig, RoadCoursePipeline
    from roadpred.records.recording import frames_from_dataset, sequence_info_from_dataset
    from roadpred.resources import data_path, resolve_suite
    from roadpred.run import run_dataset
    from roadpred.scene import load_scene


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'roadpred' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def _register_environments() -> None:
    """Register ``roadpred/RuralNight-v0`` with gymnasium (the environment itself loads on make)."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # gymnasium is a dependency; without it there is simply no environment
        return
    if "roadpred/RuralNight-v0" not in registry:
        # max_episode_steps: roadpred.env.MAX_EPISODE_STEPS (not imported here: the environment loads on make)
        register(id="roadpred/RuralNight-v0", entry_point="roadpred.env:RuralNightEnv", max_episode_steps=1000)


_register_environments()
