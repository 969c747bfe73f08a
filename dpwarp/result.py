"""A computed map with its pictures: :class:`MapResult`, what :func:`dpwarp.compute_map` and
:func:`dpwarp.compute_flip_map` return.

The engine's :class:`~dpwarp.engine.RunResult` holds the arrays and the counts; this adds
what a notebook wants of them: :meth:`MapResult.image` (the plain map, RGB), :meth:`MapResult.figure`
(the labelled figure) and ``_repr_png_`` (a notebook shows the result as that figure).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import figure
from .engine import RunResult
from .kinds import MAP_KINDS, color_scale, map_image
from .output import encode_png
from .render import flip_bands_image, to_rgb


@dataclasses.dataclass(repr=False)
class MapResult(RunResult):
    """A whole map (see :class:`~dpwarp.engine.RunResult` for the fields) that draws itself.

    :meth:`image` is the plain map as an RGB uint8 (res, res, 3) array (for
    ``matplotlib.pyplot.imshow`` or PIL), :meth:`figure` the labelled figure (axes in
    radians, a colourbar with units or the legend of the bands) in RGB, and the result
    shows itself as that figure in a notebook (``_repr_png_``).
    """

    @classmethod
    def of(cls, run: RunResult) -> "MapResult":
        """The same result, with pictures."""
        return cls(**{f.name: getattr(run, f.name) for f in dataclasses.fields(RunResult)})

    def _bgr(self, colormap: str | None, render: str):
        if self.values is None:
            raise ValueError("this result does not hold the map (keep_map=False): read NAME.npy instead")
        kind = self.kind or "flip"
        if kind not in MAP_KINDS:
            raise ValueError(f"no image for map kind {kind!r}")
        if render not in ("log", "bands"):
            raise ValueError(f"render: expected 'log' or 'bands', got {render!r}")
        if render not in MAP_KINDS[kind].renders:
            raise ValueError(f"render={render!r} does not apply to the {kind} map (it draws "
                             f"{', '.join(MAP_KINDS[kind].renders)}); 'bands' is the flip map's")
        scale = color_scale(kind, [self.values], self.params, colormap)
        if render == "bands":
            return flip_bands_image(self.values), scale
        return map_image(kind, self.values, self.status, scale), scale

    def image(self, colormap: str | None = None, render: str = "log") -> np.ndarray:
        """The map as an RGB uint8 (H, W, 3) image, one pixel per map pixel, row 0 the
        largest θ2 (``imshow`` puts it on top).  ``colormap``: one of
        :data:`dpwarp.render.COLORMAPS` (default: the map kind's); ``render="bands"``:
        Wikipedia's flip-time bands."""
        return to_rgb(self._bgr(colormap, render)[0])

    def figure_bgr(self, colormap: str | None = None, render: str = "log", size: int = 512) -> np.ndarray:
        """:meth:`figure` in OpenCV's BGR order (for ``cv2.imwrite``)."""
        img, scale = self._bgr(colormap, render)
        kind = self.kind or "flip"
        mk = MAP_KINDS[kind]
        options = mk.options_of(self.options)
        display = figure.display_size(self.params.res, size)
        side = figure.map_side(kind, scale.lo, scale.hi, scale.log, scale.colormap, mk.units(self.params, options),
                               figure.display_dims(display)[1], render=render, options=options,
                               t_max=self.params.t_max, show_missing=bool(np.isnan(self.values).any()),
                               params=self.params)
        return figure.map_figure(img, figure.map_title(kind, self.params.model),
                                 figure.figure_subtitle(self.params, kind, options),
                                 self.params.theta1_edges(), self.params.theta2_edges(), side, display,
                                 figure.axis_labels(self.params))

    def figure(self, colormap: str | None = None, render: str = "log", size: int = 512) -> np.ndarray:
        """The labelled figure as an RGB uint8 image: a title naming the map and the system,
        the settings, the map about ``size`` px wide with θ₁/θ₂ axes in radians, a colourbar
        with units (or the legend of the bands a flip by t_max can reach, or of the trust
        codes)."""
        return to_rgb(self.figure_bgr(colormap, render, size))

    def _repr_png_(self) -> bytes | None:
        if self.values is None:
            return None
        return encode_png(self.figure_bgr())
