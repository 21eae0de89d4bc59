"""symmetrynet: symmetry geometry and the SymmetryNet symmetry predictor.

``import symmetrynet`` (and so any ``symmetrynet.*`` import) loads the geometry only;
:class:`SymmetryPredictor` (the network, torch and the rest) loads on first use, so that the
pure metrics of ``ycb_eval`` can import :mod:`symmetrynet.geometry` without the model.
"""

from symmetrynet.geometry import Reflection, Rotation

__all__ = ["Reflection", "Rotation", "SymmetryPredictor"]


def __getattr__(name: str):
    if name == "SymmetryPredictor":
        from symmetrynet.predictor import SymmetryPredictor

        return SymmetryPredictor
    raise AttributeError(f"module 'symmetrynet' has no attribute {name!r}")
