"""Physical validation of the bake farm: closed forms, Radiance and SPA as references.

The suite checks the numbers a lighting designer reads (lux on surfaces, sun angles)
against the references the field trusts:

1. ``direct``     -- direct illuminance from a uniform Lambertian rectangle onto a
   parallel and a perpendicular plane, against configuration-factor closed forms;
2. ``sun``        -- a sun of known irradiance on a horizontal and a tilted plane
   (cosine law);
3. ``enclosure``  -- interreflection in a closed grey box: against Radiance (rtrace
   path tracing) point by point and against the flux-balance room average
   ``E_avg = Phi / (A (1 - rho))``;
4. ``daylight``   -- sun and sky through a window at two sun positions, against
   Radiance ``gendaylit`` (Perez), sun patch and sky part separately;
5. ``solar``      -- solar position over a year at several sites against pvlib's SPA,
   and sunrise/sunset bookkeeping;
6. ``panels``     -- the farm's luminaire model (transparent emitters in front of
   reflecting diffusers) in a grey box whose ceiling is 80 % panels, built and baked by
   the farm's own build and worker code, against the flux balance.

Modules: :mod:`.closed_forms` (pure maths), :mod:`.measure` (texels -> comparable
numbers and their noise), :mod:`.radiance` (pyradiance runners), :mod:`.ours` (the farm
functions under test, named in one place), :mod:`.scenes` (bpy scenes built with
``farm/render.py``), ``case_*`` (one module per case), :mod:`.cases` (registry),
:mod:`.report` (rows, tolerances, markdown and plots), :mod:`.cli` (``lightloop
validate``). bpy is imported only inside functions. See ``docs/validation.md``.
"""
