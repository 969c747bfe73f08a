"""Lab measurements of the kernels, beside the user's benchmark (``dpwarp bench``).

* :mod:`.driver` (``python -m tools.lab.driver``): every map kind's rate, lane refill on and
  off, the occupancy curve, optionally beside an older revision's source tree;
  :mod:`.driver_rows` holds its rows (also the register-cap rows of ``tools/gpu_registers.sh``);
* :mod:`.floor` (``python -m tools.lab.floor``): a step's operations counted in the generated
  code over the machine's measured peak rates; :mod:`.objcode` counts a compiled CPU
  kernel's hot loop (vector width, FMAs) in its object file.
"""
