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
