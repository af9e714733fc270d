"""The numpy disc-stamping raster canvas the environments drew with before Pillow: kept
only so that benchmarks/render.py can time it beside the Pillow canvas (same interface)."""

from __future__ import annotations

import numpy as np

__all__: list[str] = []


class Canvas:
    """H x W x 3 uint8 image with world coordinates mapped by (x0, x1, y0, y1)."""

    def __init__(self, width, height, xlim, ylim, background=(255, 255, 255)):
        self.img = np.empty((height, width, 3), dtype=np.uint8)
        self.img[:] = background
        self.w, self.h = width, height
        self.xlim, self.ylim = xlim, ylim
        yy, xx = np.mgrid[0:height, 0:width]
        self._xx, self._yy = xx, yy

    def _px(self, x, y):
        px = (x - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * (self.w - 1)
        py = (1.0 - (y - self.ylim[0]) / (self.ylim[1] - self.ylim[0])) * (self.h - 1)
        return px, py

    def disc(self, x, y, radius_px, color):
        px, py = self._px(x, y)
        r = int(np.ceil(radius_px)) + 1
        x0, x1 = max(int(px) - r, 0), min(int(px) + r + 1, self.w)
        y0, y1 = max(int(py) - r, 0), min(int(py) + r + 1, self.h)
        if x0 >= x1 or y0 >= y1:
            return
        sub = (self._xx[y0:y1, x0:x1] - px) ** 2 + (self._yy[y0:y1, x0:x1] - py) ** 2 <= radius_px**2
        self.img[y0:y1, x0:x1][sub] = color

    def line(self, xa, ya, xb, yb, color, width_px=2.0):
        pa, pb = np.array(self._px(xa, ya)), np.array(self._px(xb, yb))
        n = int(np.hypot(*(pb - pa))) + 2
        for t in np.linspace(0.0, 1.0, n):
            p = pa + t * (pb - pa)
            x, y = self._world(p)
            self.disc(x, y, width_px / 2.0, color)

    def polyline(self, xs, ys, color, width_px=2.0):
        for i in range(len(xs) - 1):
            self.line(xs[i], ys[i], xs[i + 1], ys[i + 1], color, width_px)

    def fill_above(self, y, color):
        self.img[:int(round(self._px(0.0, y)[1])), :] = color

    def _world(self, p):
        x = self.xlim[0] + p[0] / (self.w - 1) * (self.xlim[1] - self.xlim[0])
        y = self.ylim[0] + (1.0 - p[1] / (self.h - 1)) * (self.ylim[1] - self.ylim[0])
        return x, y
