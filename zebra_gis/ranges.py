"""The bounds and defaults of the numeric options the command line and the QGIS plugin share.

One definition per option: ``zebra-gis`` builds its ``click`` types from these and the QGIS
Processing algorithms their ``QgsProcessingParameterNumber`` bounds, so that a value one of them
accepts the other accepts too (they drifted: the detector score threshold was ``(0, 1)`` on the
command line, ``[0.01, 1]`` in QGIS and ``(0, 1]`` in the library). Where the library function
checks the option, it checks it with the same range.

QGIS's bounds are inclusive; an open bound (``low_open``, ``high_open``) is given to QGIS as the
bound itself and the value on it is refused when the algorithm runs, by the library's check
(:meth:`NumberRange.check`), in one line.

This module imports nothing heavy: the plugin reads it when QGIS lists the algorithms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = ["NumberRange", "SCORE_THRESHOLD", "CLS_THRESHOLD", "OSM_MARGIN_M", "TOLERANCE_M", "MAX_DIST_M",
           "THREADS", "MATCH_DISTANCE_M"]


@dataclass(frozen=True)
class NumberRange:
    """The values a numeric option takes: ``low`` to ``high`` (None: unbounded) and its default.

    Attributes
    ----------
    name : str
        The library's keyword (named in the error message).
    low, high : float or None
        The bounds; None: none on that side.
    low_open, high_open : bool
        The bound itself is not allowed (``value > low`` rather than ``>=``).
    default : float or None
        The value used when the option is not given; None: the option has none of its own (the
        library takes it from elsewhere, such as a model's metadata).
    integer : bool
        Whole numbers only.
    """

    name: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    default: float | None = None
    integer: bool = False

    def check(self, value: Any, *, option: str | None = None) -> Any:
        """``value`` checked against the range (:func:`zebra_gis.errors.check_number`).

        Parameters
        ----------
        value : Any
            The value given.
        option : str, optional, keyword-only
            The command-line option to name in the message (``--max-dist``).

        Returns
        -------
        int or float
            The value (an int for an ``integer`` range).

        Raises
        ------
        OptionError
            Not a finite number within the range.
        """
        from zebra_gis.errors import check_number

        return check_number(self.name, value, option=option, low=self.low, high=self.high, low_open=self.low_open,
                            high_open=self.high_open, integer=self.integer)

    def __contains__(self, value: object) -> bool:
        """Whether ``value`` is a finite number within the range (no exception)."""
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            return False
        if self.integer and value != int(value):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return not (self.high is not None and (value > self.high or (self.high_open and value == self.high)))


#: Detector score threshold (``detect --score-threshold``, QGIS *detect* SCORE_THRESHOLD); its
#: default is the model's (``score_threshold_verified``), so none here. 1 keeps nothing (no score
#: reaches it).
SCORE_THRESHOLD = NumberRange("score_threshold", 0.0, 1.0, low_open=True)
#: Classifier probability threshold (``detect --cls-threshold``, QGIS *detect* CLS_THRESHOLD); its
#: default is the classifier's (0.5 for the shipped one).
CLS_THRESHOLD = NumberRange("cls_threshold", 0.0, 1.0)
#: OSM data used within this many metres of the area (``detect --osm-margin``, QGIS *detect*
#: OSM_MARGIN; "all" / OSM_WHOLE_FILE: the whole file).
OSM_MARGIN_M = NumberRange("osm_margin_m", 0.0, 100_000.0, high_open=True, default=300.0)
#: Intersection consolidation tolerance in metres (``roads --tolerance``, QGIS *roads* TOLERANCE;
#: the library takes any positive tolerance).
TOLERANCE_M = NumberRange("tolerance_m", 0.0, 1000.0, low_open=True, default=10.0)
#: The farthest a crossing to export may lie from a road, metres (``export-osm --max-dist``, QGIS
#: *export_osm* MAX_DIST).
MAX_DIST_M = NumberRange("max_dist_m", 0.5, 100.0, default=15.0)
#: onnxruntime threads of the models (``--threads``, QGIS *detect* THREADS).
THREADS = NumberRange("threads", 1, 256, default=2, integer=True)
#: Metres within which a detection's centre matches an OSM crossing in the verification report
#: against OSM (``evaluate --detections --match-distance``, ``match_distance_m`` of
#: :func:`zebra_gis.verification_report.evaluate_verification`); the default is the conflation's
#: radius (:data:`zebra_gis.conflate.NEAR_M`, ``OSM_MATCH_DISTANCE_M``). The QGIS plugin has no
#: evaluation algorithm.
MATCH_DISTANCE_M = NumberRange("match_distance_m", 0.1, 50.0, default=5.0)
