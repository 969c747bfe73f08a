"""``dpwarp explore``: a local web app that pans and zooms the (θ1, θ2) plane of the chaos maps.

Every tile of every view is computed for that view (at screen resolution, coarse
first, then in time slices with its state kept between them) through dpwarp's map
registry, cached, and dropped from the queue when the browser no longer shows it.  Modules:

``view``       the tile pyramid over the plane and the validated query of a request;
``compute``    every call into dpwarp's compute API (maps, colour scales, trajectories);
``scheduler``  the bounded tile queue, cancellation, the in-memory tile cache and the store of
               unfinished tiles' states (spilled to disk beyond its memory);
``server``     the aiohttp application (HTTP routes, static files);
``static/``    the page (HTML/JS/CSS) and the vendored Leaflet viewer.

See docs/explore.md.
"""
