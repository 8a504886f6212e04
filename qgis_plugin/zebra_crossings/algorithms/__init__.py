"""The provider's algorithms (each a thin shell around one zebra_gis call)."""

from .detect import DetectCrossingsAlgorithm
from .export_osm import ExportOsmAlgorithm
from .orientation import OrientationAlgorithm
from .roads import RoadModelAlgorithm
from .verify import VerifyCrossingsAlgorithm

ALGORITHMS = (
    DetectCrossingsAlgorithm,
    RoadModelAlgorithm,
    OrientationAlgorithm,
    VerifyCrossingsAlgorithm,
    ExportOsmAlgorithm,
)

__all__ = ["ALGORITHMS"]
