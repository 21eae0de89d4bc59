"""symmetrynet: symmetry geometry and the SymmetryNet symmetry predictor."""

from symmetrynet.geometry import Reflection, Rotation
from symmetrynet.predictor import SymmetryPredictor

__all__ = ["Reflection", "Rotation", "SymmetryPredictor"]
