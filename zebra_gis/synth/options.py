"""Options of the synthetic orthophoto renderer (:class:`SynthOptions`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from zebra_gis.errors import OptionError

__all__ = ["SynthOptions", "DEGRADATION_FLAGS"]

#: Boolean fields of :class:`SynthOptions` that switch one degradation on/off (CLI ``--no-<flag>``).
DEGRADATION_FLAGS = (
    "wear",
    "shadows",
    "trees",
    "vehicles",
    "patches",
    "color_cast",
    "blur",
    "noise",
    "jpeg",
)


#: The pixel sizes (m/px) the renderer draws at: drone orthophotos to satellite imagery (the
#: detector is measured to work at 0.05-0.25 m; coarser renders show how it fails).
GSD_RANGE_M = (0.03, 0.50)

@dataclass(frozen=True)
class SynthOptions:
    """What to draw and which degradations to apply; every random draw is seeded by the scene seed.

    Shares are probabilities in ``[0, 1]`` (per crossing, per arm, per road ...).

    Parameters
    ----------
    arm_crossings : float
        Share of intersection arms without an OSM crossing that get a zebra anyway.
    diagonal_share : float
        Share of crossings (without a skew given by an OSM crossing way) drawn skewed.
    max_skew_deg : float
        Largest skew (degrees) between the walking direction and the road normal.
    stripe_width_m, gap_m, stripe_length_m : tuple of float
        Uniform ranges of the zebra geometry.
    wear : bool
        Worn / faded paint (wheel tracks and patchy wear); ``wear_share`` of crossings are worn.
    shadows : bool
        Shadows cast by buildings, trees, railings and vehicles (sun given by ``sun_*``).
    trees : bool
        Tree canopies (OSM trees, street trees, and ``tree_on_crossing_share`` over crossings).
    vehicles : bool
        Parked and moving vehicles with shadows; ``vehicle_on_crossing_share`` stand on crossings.
    patches : bool
        Asphalt repair patches and cracks (some painted over crossings).
    color_cast, blur, noise, jpeg : bool
        Global camera degradations.
    negatives : bool
        Hard negatives (stop lines, parking bays, hatched areas, bicycle crossings, tram tracks,
        railway sleepers, railing shadows, striped roofs). Dashed lane lines are always drawn.
    sun_azimuth_deg, sun_elevation_deg : float or None
        Fixed sun position, or ``None`` to draw it from the seed (azimuth 110–250°, elevation 35–62°).
    supersample : int
        Supersampling factor of the anti-aliased rasteriser for markings (≥ 2).
    driving_side : str
        ``"right"`` (continental Europe, the Americas) or ``"left"`` (Singapore, Japan, the UK,
        Australia, India ...): the half of a two-way street the stop lines and lane arrows of an
        arm are painted on (the incoming lane's).
    """

    arm_crossings: float = 0.35
    diagonal_share: float = 0.15
    max_skew_deg: float = 35.0
    stripe_width_m: tuple[float, float] = (0.4, 0.6)
    gap_m: tuple[float, float] = (0.4, 0.8)
    stripe_length_m: tuple[float, float] = (2.5, 6.0)
    wear: bool = True
    wear_share: float = 0.3
    shadows: bool = True
    trees: bool = True
    tree_on_crossing_share: float = 0.12
    vehicles: bool = True
    vehicle_on_crossing_share: float = 0.2
    patches: bool = True
    patch_on_crossing_share: float = 0.1
    color_cast: bool = True
    blur: bool = True
    noise: bool = True
    jpeg: bool = True
    negatives: bool = True
    bicycle_crossing_share: float = 0.2
    sun_azimuth_deg: float | None = None
    sun_elevation_deg: float | None = None
    supersample: int = 4
    driving_side: str = "right"
    extra: dict = field(default_factory=dict, compare=False, hash=False)

    def __post_init__(self) -> None:
        for name in ("arm_crossings", "diagonal_share", "wear_share", "tree_on_crossing_share",
                     "vehicle_on_crossing_share", "patch_on_crossing_share", "bicycle_crossing_share"):
            v = getattr(self, name)
            if not 0.0 <= float(v) <= 1.0:
                raise OptionError(f"SynthOptions.{name} must be a share in [0, 1], got {v}")
        if not 0.0 <= self.max_skew_deg <= 60.0:
            raise OptionError(f"SynthOptions.max_skew_deg must be in [0, 60], got {self.max_skew_deg}")
        az, el = self.sun_azimuth_deg, self.sun_elevation_deg
        if az is not None and not math.isfinite(float(az)):
            raise OptionError(f"SynthOptions.sun_azimuth_deg must be a finite number of degrees, got {az}")
        if el is not None and not 0.0 < float(el) <= 90.0:  # also refuses NaN
            raise OptionError(f"SynthOptions.sun_elevation_deg must be in (0, 90] degrees, got {el}")
        if int(self.supersample) < 1 or int(self.supersample) > 8:
            raise OptionError(f"SynthOptions.supersample must be 1..8, got {self.supersample}")
        if self.driving_side not in ("right", "left"):
            raise OptionError(f"SynthOptions.driving_side must be 'right' or 'left', got {self.driving_side!r}")
        for name in ("stripe_width_m", "gap_m", "stripe_length_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise OptionError(f"SynthOptions.{name} must be (low, high) with 0 < low <= high")

    def without(self, *flags: str) -> SynthOptions:
        """Return a copy with the named boolean options switched off."""
        names = {f.name for f in fields(self)}
        for f in flags:
            if f not in names:
                raise OptionError(f"unknown SynthOptions field {f!r}")
        off: dict[str, Any] = {f: False for f in flags}
        return replace(self, **off)

    def clean(self) -> SynthOptions:
        """A copy with every degradation off (for label-alignment checks)."""
        return self.without(*DEGRADATION_FLAGS)

    def to_dict(self) -> dict:
        """Plain-dict form (for metadata)."""
        d = asdict(self)
        d.pop("extra", None)
        return d
