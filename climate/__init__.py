"""Climate: solar position, weather files, the all-weather sky, sky patches and annual metrics.

A pure floor (NumPy; pvlib where a function says so) that imports only ``bundle``. The
farm, the scenario layer, the add-on and the demo use it; ``docs/climate.md`` has the
formulas and the symbols the code uses.

* ``solar`` -- solar position (one function, ``method="spa" | "noaa" | "auto"``), the room
  frame and Blender's sun and sky angles;
* ``efficacy`` -- Perez et al. (1990) luminous efficacies;
* ``weather`` -- EPW and TMY3 files (pvlib's readers), the offline default, time semantics;
* ``perez`` -- the Perez, Seals, Michalsky (1993) all-weather sky;
* ``patches`` -- the Reinhart subdivision of the Tregenza sky in Radiance's numbering;
* ``sky`` -- a year of skies as patch and sun vectors (``d_t = D_patch s_t + D_sun sun_t``);
* ``metrics`` -- DA, sDA, ASE, UDI and the target met;
* ``analytic`` -- a box room with a window in closed form (daylight coefficients, exact sky).
"""
