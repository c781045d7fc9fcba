"""Pictures a lighting designer shows a client, all weighted sums of the bundle's bases.

Pure (NumPy, matplotlib and Pillow); imports only :mod:`..bundle`. Formulas in
docs/pictures.md.

* :mod:`.bases` -- basis images stored planar and their superposition
  (:func:`compose`, :func:`compose_many`), illuminance / luminance of an image;
* :mod:`.tonemap` -- the fixed-exposure sRGB display and Hable's filmic curve, exposure per
  picture or per run;
* :mod:`.falsecolor` -- fixed linear/log scales, colour bins, the legend burnt in,
  :func:`render_falsecolor` (lux on lightmaps, cd/m^2 on camera views);
* :mod:`.isolux` -- plan grids, isolines, EN 12464-1's Emin / Emean / Emax / U0,
  :func:`isolux_plan`;
* :mod:`.canvas` -- PNGs with captions and legends, written with their float data (NPZ).
"""

from .bases import (BasisStack, PictureError, available_bases, compose, compose_many,
                    compose_planes, load_basis, photometric)
from .falsecolor import (ILLUMINANCE, ILLUMINANCE_LOG, LUMINANCE, LUMINANCE_LOG, FalseColour,
                         Scale, make_falsecolor, render_falsecolor)
from .isolux import (IsoluxPlan, PlanFace, PlanGrid, PlanMarks, PlanStats, isolines, isolux_plan,
                     plan_from_atlas, plan_stats)
from .tonemap import auto_exposure, exposure_for, filmic8, to_srgb8, tone_curve

__all__ = ["BasisStack", "PictureError", "available_bases", "compose", "compose_many",
           "compose_planes", "load_basis", "photometric", "ILLUMINANCE", "ILLUMINANCE_LOG",
           "LUMINANCE", "LUMINANCE_LOG", "FalseColour", "Scale", "make_falsecolor",
           "render_falsecolor", "IsoluxPlan", "PlanFace", "PlanGrid", "PlanMarks", "PlanStats",
           "isolines", "isolux_plan", "plan_from_atlas", "plan_stats", "auto_exposure",
           "exposure_for", "filmic8", "to_srgb8", "tone_curve"]
