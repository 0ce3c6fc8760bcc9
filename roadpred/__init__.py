"""roadpred: a test bench for camera-based road-course prediction at night.

Reproduces Limmer et al., "Robust Deep-Learning-Based Road-Prediction for Augmented Reality Navigation
Systems" (ITSC 2016) on synthetic data with exact ground truth. See README.md and DESIGN.md.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("roadpred")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]


def _register_environments() -> None:
    """Register ``roadpred/RuralNight-v0`` with gymnasium (the environment itself loads on make)."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # gymnasium comes with highway-env; without it there is simply no environment
        return
    if "roadpred/RuralNight-v0" not in registry:
        # max_episode_steps: roadpred.env.MAX_EPISODE_STEPS (not imported here: the environment loads on make)
        register(id="roadpred/RuralNight-v0", entry_point="roadpred.env:RuralNightEnv", max_episode_steps=1000)


_register_environments()
