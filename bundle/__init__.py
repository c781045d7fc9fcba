"""The bundle: the one hand-off between the bpy side (farm, add-on) and the pure side.

The ground floor of lightloop: it imports nothing else of ours, and everything else may
import it. ``format`` (Bundle, Fixture, Sensor, load, save, validate), ``schema`` (the declarative
checks that the format and room files use), ``atomic`` (files written as sets, never
half-written), ``outputs`` (which paths a command may write: never a user's file, never
inside a bundle), ``progress`` (terminal progress for long runs), ``lightmaps`` (the EXR
images), ``views`` (what is shown and how people name fixtures), ``jsonio`` (NumPy values to
JSON for every summary and record file, user TOML files read with clear errors), ``errors``
(the one user-facing error class), ``daylight`` (version 2: sky-patch and sun-patch
daylight coefficients, the workplane).
The format is specified in docs/bundle.md.
"""

from .atomic import (OutputError, atomic_write_bytes, atomic_write_files, atomic_write_text,
                     make_staging_dir, swap_in_dir)
from .daylight import DaylightCoefficients, Workplane, reinhart_patch_count
from .errors import UserError
from .format import (CHANNELS, FORMAT, LIGHTMAPS, MANIFEST, READABLE_VERSIONS, TRANSPORT, VERSION,
                     Bundle, BundleError, Fixture, Sensor, load_bundle, normalise, save_bundle)
from .jsonio import dumps as json_dumps
from .jsonio import jsonable, read_toml
from .outputs import claim_file, claim_files, claim_folder, refuse_inside_bundle
from .views import (LUMINANCE_WEIGHTS, display_set, find_fixture, fixture_number,
                    reading_luminance, sensor_of_fixture, sensor_models_note)

__all__ = ["OutputError", "atomic_write_bytes", "atomic_write_files", "atomic_write_text",
           "make_staging_dir", "swap_in_dir", "claim_file", "claim_files", "claim_folder",
           "refuse_inside_bundle", "UserError", "CHANNELS", "FORMAT", "LIGHTMAPS", "MANIFEST",
           "TRANSPORT", "VERSION", "READABLE_VERSIONS", "DaylightCoefficients", "Workplane",
           "reinhart_patch_count", "Bundle", "BundleError", "Fixture", "Sensor", "load_bundle",
           "normalise", "save_bundle", "LUMINANCE_WEIGHTS", "display_set", "find_fixture",
           "fixture_number", "reading_luminance", "sensor_of_fixture", "sensor_models_note", "jsonable", "json_dumps",
           "read_toml"]
