"""The canvas ``render_mode="rgb_array"`` draws on: Pillow's ImageDraw in world coordinates.

Needs Pillow (``pip install 'ktdfb[render]'``; matplotlib brings it too), imported when a
frame is first drawn.  A frame costs about a millisecond (``benchmarks/render.py``).
"""

from __future__ import annotations

import os

import numpy as np

__all__: list[str] = []


def _pil():
    try:
        from PIL import Image, ImageDraw
    except ImportError:
        raise ImportError("render_mode='rgb_array' needs Pillow: pip install 'ktdfb[render]'") from None
    return Image, ImageDraw


class Canvas:
    """A width x height RGB image; world (x, y) in xlim x ylim, y up."""

    def __init__(self, width, height, xlim, ylim, background=(255, 255, 255)):
        Image, ImageDraw = _pil()
        self.image = Image.new("RGB", (width, height), tuple(background))
        self.draw = ImageDraw.Draw(self.image)
        self.w, self.h = width, height
        self.xlim, self.ylim = xlim, ylim

    def _px(self, x, y):
        px = (x - self.xlim[0]) / (self.xlim[1] - self.xlim[0]) * (self.w - 1)
        py = (1.0 - (y - self.ylim[0]) / (self.ylim[1] - self.ylim[0])) * (self.h - 1)
        return px, py

    def disc(self, x, y, radius_px, color):
        px, py = self._px(x, y)
        self.draw.ellipse((px - radius_px, py - radius_px, px + radius_px, py + radius_px), fill=tuple(color))

    def line(self, xa, ya, xb, yb, color, width_px=2.0):
        self.polyline((xa, xb), (ya, yb), color, width_px)

    def polyline(self, xs, ys, color, width_px=2.0):
        pts = [self._px(float(x), float(y)) for x, y in zip(xs, ys)]
        w = max(1, int(round(width_px)))
        self.draw.line(pts, fill=tuple(color), width=w, joint="curve")
        if w > 2:   # round caps, as a stroke of discs would have
            r = w / 2.0
            for px, py in (pts[0], pts[-1]):
                self.draw.ellipse((px - r, py - r, px + r, py + r), fill=tuple(color))

    def fill_above(self, y, color):
        """Paint everything above world height ``y``."""
        self.draw.rectangle((0, 0, self.w, int(round(self._px(0.0, y)[1])) - 1), fill=tuple(color))

    @property
    def img(self) -> np.ndarray:
        """The frame, H x W x 3 uint8."""
        return np.asarray(self.image, dtype=np.uint8)


RENDER_MODES = (None, "rgb_array", "human")


def check_render_mode(render_mode) -> None:
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")


class RenderMixin:
    """Gymnasium's render modes over an environment's ``_frame()`` (an H x W x 3 image):
    ``"rgb_array"`` returns the frame; ``"human"`` shows it in a pygame window (``pip
    install 'ktdfb[human]'``), refreshed by every ``reset`` and ``step`` at ``render_fps``."""

    _window = None
    _clock = None

    def render(self):
        if self.render_mode is None:
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _shown(self, result):
        """``result`` of reset / step, after drawing it in human mode."""
        if self.render_mode == "human":
            self.render()
        return result

    def _show(self, frame):
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
        except ImportError:
            raise ImportError("render_mode='human' needs a window library: pip install 'ktdfb[human]' "
                              "(pygame)") from None
        h, w, _ = frame.shape
        if self._window is None:
            pygame.display.init()
            pygame.display.set_caption(type(self).__name__)
            self._window = pygame.display.set_mode((w, h))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        self._window.blit(pygame.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
        pygame.display.flip()
        self._clock.tick(self.metadata.get("render_fps", 30))

    def close(self):
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = None
        super().close()
