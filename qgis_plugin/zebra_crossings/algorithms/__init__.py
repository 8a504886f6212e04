"""The provider's algorithms (each a thin shell around one zebra_gis call)."""

from .detect import DetectCrossingsAlgorithm
from .orientation import OrientationAlgorithm
from .roads import RoadModelAlgorithm
from .verify import VerifyCrossingsAlgorithm

ALGORITHMS = (
    DetectCrossingsAlgorithm,
    RoadModelAlgorithm,
    OrientationAlgorithm,
    VerifyCrossingsAlgorithm,
)

__all__ = ["ALGORITHMS"]
