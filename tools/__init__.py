"""The lab: measurement tools of dpwarp's development, run from a source checkout.

They are not part of the installed package (the wheel ships ``dpwarp`` and
``dpwarp.kernels`` only); run them from the repository root, where ``tools`` is
importable (``python -m tools.NAME``, ``bash tools/gpu_NAME.sh OUTDIR``):

* ``gpu_session.sh OUTDIR``: every GPU measurement below in one go, each step bounded in time;
  ``gpu_check.sh`` (the CUDA half of the suite, flip maps), ``gpu_driver.sh`` (the driver rows),
  ``gpu_tail.sh`` (a map's wall beside its floors), ``gpu_registers.sh`` (register caps),
  ``gpu_maps.sh`` (every map kind), ``gpu_adaptive.sh``, ``gpu_animate.sh``, ``gpu_explore.sh``,
  ``gpu_scale.sh`` (tiled runs, kill and resume), ``gpu_systems.sh`` (the CUDA tests of the
  systems of any length and the tangent kinds, a triple volume, Wikipedia's map, the systems and
  main benches; ``ONLY="tests volume"`` runs part of it);
* :mod:`tools.lab.driver`: every map kind's rate, lane refill on/off, the occupancy curve
  (beside an older source tree with ``--old-src``); :mod:`tools.lab.floor`: the arithmetic
  floor of a step and the machine's peak rates (:mod:`tools.lab.objcode` counts the compiled code);
* :mod:`tools.tail_bound`, :mod:`tools.refill_model`: what bounds a map's schedule;
* :mod:`tools.explore_latency`, :mod:`tools.time_adaptive`, :mod:`tools.compile_cuda`.

What they measured, run by run: ``tools/NOTEBOOK.md``.
"""
