"""Climate: solar position, weather files, the all-weather sky, sky patches and annual metrics.

A pure floor (NumPy; pvlib where a function says so) that imports only ``bundle``. The
farm, the scenario layer, the add-on and the demo use it; ``docs/climate.md`` has the
formulas and the symbols the code uses.

* ``solar`` -- solar position (one function, ``method="spa" | "noaa" | "auto"``), the room
  frame and Blender's sun and sky angles;
* ``efficacy`` -- Perez et al. (1990) luminous efficacies;
"""
