"""The bundle: the one hand-off between the bpy side (farm, add-on) and the pure side.

The ground floor of lightloop: it imports nothing else of ours, and everything else may
import it. ``format`` (Bundle, Fixture, Sensor, load, save, validate), ``atomic`` (files
written as sets, never half-written), ``lightmaps`` (the EXR images), ``views`` (what is
shown and how people name fixtures), ``errors`` (the one user-facing error class),
``daylight`` (version 2: sky-patch and sun-patch daylight coefficients, the workplane).
The format is specified in docs/bundle.md.
"""

from .atomic import (OutputError, atomic_write_bytes, atomic_write_files, atomic_write_text,
                     swap_in_dir)
from .daylight import DaylightCoefficients, Workplane, reinhart_patch_count
from .errors import UserError
from .format import (CHANNELS, FORMAT, LIGHTMAPS, MANIFEST, READABLE_VERSIONS, TRANSPORT, VERSION,
                     Bundle, BundleError, Fixture, Sensor, load_bundle, normalise, save_bundle)
from .views import (LUMINANCE_WEIGHTS, display_set, find_fixture, fixture_number,
                    reading_luminance, sensor_of_fixture)

__all__ = ["OutputError", "atomic_write_bytes", "atomic_write_files", "atomic_write_text",
           "swap_in_dir", "UserError", "CHANNELS", "FORMAT", "LIGHTMAPS", "MANIFEST",
           "TRANSPORT", "VERSION", "READABLE_VERSIONS", "DaylightCoefficients", "Workplane",
           "reinhart_patch_count", "Bundle", "BundleError", "Fixture", "Sensor", "load_bundle",
           "normalise", "save_bundle", "LUMINANCE_WEIGHTS", "display_set", "find_fixture",
           "fixture_number", "reading_luminance", "sensor_of_fixture"]
