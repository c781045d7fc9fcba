"""Quality presets: resolution, samples, bounces and adaptive thresholds per basis kind.

Pure data (no bpy). The measured time and noise of each preset are in ``docs/farm.md``;
``benchmarks/bake.py`` re-measures them. Every field here goes into the content hash of
the tasks it affects (``farm/plan.py``), so changing a preset re-bakes exactly what it
touches.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

from ..bundle import UserError

ANGLE_EDGES_DEG = tuple(float(x) for x in range(0, 91, 10))  # 9 bands of 10 deg (paper: 10 deg steps)


@dataclass(frozen=True)
class Quality:
    name: str
    # lightmaps (Cycles DIFFUSE bakes; Cycles does not denoise these)
    lightmap_px: int
    bake_samples: int
    bake_adaptive_threshold: float
    # sensor readings (farm/sensor_render.py; BOX pixel filter, no denoising: unbiased means):
    # per sensor one render of its floor-disc window (pixel ortho_pixel_m, sensor_samples per
    # pixel) and one 1-pixel render of its cosine probe (probe_samples), each with every
    # fixture's light group (light-group renders never use adaptive sampling); daylight:
    # the same per time at daylight_sensor_samples / daylight_probe_samples, adaptive
    ortho_pixel_m: float
    sensor_samples: int
    sensor_adaptive_threshold: float
    daylight_sensor_samples: int
    probe_samples: int
    daylight_probe_samples: int
    # angle-resolved sensor renders (equidistant 180 deg fisheye)
    fisheye_px: int
    fisheye_samples: int
    # daylight by angle (D_by_angle): one fisheye per sensor per daylight time
    d_by_angle: bool
    d_fisheye_px: int
    d_fisheye_samples: int
    # camera views: fraction of the view's own resolution
    view_scale: float
    view_samples: int
    view_adaptive_threshold: float
    # light paths. Diffuse bounces N keep 1 - rho^(N+1) of the interreflected room
    # average (docs/validation.md): draft 5 -> 98.4 % at rho 0.5 (3 lost 6.3 %; measured
    # on conference-60 draft tasks, 5 costs the same time within the +-5 % noise)
    max_bounces: int
    diffuse_bounces: int
    # every basis: glazing panes are Transparent BSDFs, and paths pass through area lights
    # to the luminaire bodies behind them (the panel model, docs/farm.md "Luminaires"); a
    # path that runs out ends at the next lamp or pane as if it were black
    transparent_bounces: int = 8
    adaptive_min_samples: int = 0
    margin_px: int = 2
    gutter_px: int = 2
    angles_chunk: int = 10  # sensors per angle task (one persistent Cycles session each)
    # display bases denoised with OpenImageDenoise (raw kept; sensor transport never): any of
    # "fixture_lightmap", "daylight_lightmap", "fixture_view", "daylight_view" (all by default:
    # measured to help at draft; farm/denoise.py, docs/farm.md "Denoising")
    denoise_display: tuple[str, ...] = ("fixture_lightmap", "daylight_lightmap", "fixture_view", "daylight_view")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    def with_(self, **kw: Any) -> "Quality":
        return replace(self, **kw)


PRESETS: dict[str, Quality] = {
    "draft": Quality("draft", lightmap_px=128, bake_samples=16, bake_adaptive_threshold=0.1,
                     ortho_pixel_m=0.05, sensor_samples=256, sensor_adaptive_threshold=0.02,
                     daylight_sensor_samples=32, probe_samples=8192, daylight_probe_samples=512,
                     fisheye_px=32, fisheye_samples=32,
                     d_by_angle=False, d_fisheye_px=24, d_fisheye_samples=16,
                     view_scale=0.2, view_samples=12, view_adaptive_threshold=0.1,
                     max_bounces=6, diffuse_bounces=5),
    "preview": Quality("preview", lightmap_px=256, bake_samples=64, bake_adaptive_threshold=0.05,
                       ortho_pixel_m=0.05, sensor_samples=1024, sensor_adaptive_threshold=0.01,
                       daylight_sensor_samples=128, probe_samples=32768, daylight_probe_samples=2048,
                       fisheye_px=64, fisheye_samples=128,
                       d_by_angle=True, d_fisheye_px=24, d_fisheye_samples=16,
                       view_scale=0.5, view_samples=24, view_adaptive_threshold=0.05,
                       max_bounces=8, diffuse_bounces=6),
    "final": Quality("final", lightmap_px=1024, bake_samples=256, bake_adaptive_threshold=0.02,
                     ortho_pixel_m=0.025, sensor_samples=4096, sensor_adaptive_threshold=0.005,
                     daylight_sensor_samples=512, probe_samples=131072, daylight_probe_samples=8192,
                     fisheye_px=128, fisheye_samples=512,
                     d_by_angle=True, d_fisheye_px=64, d_fisheye_samples=128,
                     view_scale=1.0, view_samples=256, view_adaptive_threshold=0.01,
                     max_bounces=12, diffuse_bounces=8),
}


class QualityError(UserError, ValueError):
    pass


def get_quality(q: str | Quality) -> Quality:
    if isinstance(q, Quality):
        return q
    if q not in PRESETS:
        raise QualityError(f"unknown quality {q!r}; use one of {', '.join(PRESETS)}")
    return PRESETS[q]
