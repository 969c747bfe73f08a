"""Device code of dpwarp: Warp functions and kernels only, no I/O.

Shipped as ``dpwarp.kernels`` (setup.py maps this folder there).  One concept a module:

``models``        the equations of motion (right-hand side, energy, tangent) of each model
``solvers``       the solvers (their protocol, step controllers, the registry ``SOLVERS``)
``integrators``   Butcher tableaux and fixed steps; ``embedded`` the adaptive pairs, the PI controller
``systems``       what a pixel carries (state, + tangent vector, + twin) and how it is stepped
``observer``      the observer protocol (hooks the driver calls) and the solvers' step clocks
``flip``          the flip-time observer; ``sensitivity`` the FTLE, horizon and energy observers
``driver``        the one advance driver of every map (per-pixel loop, CPU SIMD lanes)
``layout``        pixel orders and the refill list; ``options`` how a kernel is built
``fixed``         the fixed-length kernel (throughput reference); ``frames`` video frames
``grid``, ``ensemble``, ``status``: start grids, trajectories of N states, status codes
"""
