"""A bird's-eye-view picture of a frame (``cowin inspect --png``), drawn with numpy + Pillow.

Points are coloured by height; complete footprints are outlined solid (orange), observed
footprints dashed (magenta), and a short line marks each box's heading. As conventions.py says, the
picture puts +x to the right and +y up (image rows are flipped relative to BEV map rows); the
arrays never are.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int, UInt8
from PIL import Image, ImageDraw

from cowin.data.frame import Frame

COMPLETE_COLOUR = (255, 140, 0)
OBSERVED_COLOUR = (255, 0, 255)
BACKGROUND = (12, 12, 16)
# Height colour ramp (dark blue -> sky blue -> white) over z_range, as (stop, r, g, b); it holds
# no orange or magenta, so the outlines stay readable on top of any point.
_RAMP = np.array([[0.0, 30, 50, 150], [0.5, 90, 160, 230], [1.0, 240, 240, 240]])
_DASH = 0.6  # metres per dash (and per gap) of observed outlines


@dataclass(frozen=True, kw_only=True)
class BevView:
    """The metric window of the picture and its resolution."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    metres_per_pixel: float

    @property
    def size(self) -> tuple[int, int]:
        """Image ``(width, height)`` in pixels."""
        width = round((self.x_range[1] - self.x_range[0]) / self.metres_per_pixel)
        height = round((self.y_range[1] - self.y_range[0]) / self.metres_per_pixel)
        return max(width, 1), max(height, 1)

    def to_pixels(self, xy: Float[np.ndarray, "N 2"]) -> Float[np.ndarray, "N 2"]:
        """``(col, row)`` image coordinates; row 0 is the top, i.e. the largest y."""
        col = (xy[:, 0] - self.x_range[0]) / self.metres_per_pixel
        row = (self.y_range[1] - xy[:, 1]) / self.metres_per_pixel
        return np.stack([col, row], axis=1)


def default_view(frame: Frame, metres_per_pixel: float, max_range: float = 80.0) -> BevView:
    """A square window centred on the sensor holding the points (up to ``max_range``) and boxes."""
    extent = [float(np.abs(frame.points[:, :2]).max(initial=1.0))]
    extent += [float(np.abs(inst.footprint).max()) for inst in frame.instances]
    reach = min(max(extent[0], 1.0), max_range)
    reach = max([reach, *extent[1:]]) + 1.0
    return BevView(
        x_range=(-reach, reach), y_range=(-reach, reach), metres_per_pixel=metres_per_pixel
    )


def height_colours(
    z: Float[np.ndarray, " N"], z_range: tuple[float, float]
) -> UInt8[np.ndarray, "N 3"]:
    """RGB per point from its height, clipped to ``z_range``."""
    t = np.clip((z - z_range[0]) / (z_range[1] - z_range[0]), 0.0, 1.0)
    rgb = [np.interp(t, _RAMP[:, 0], _RAMP[:, channel]) for channel in (1, 2, 3)]
    return np.stack(rgb, axis=1).astype(np.uint8)


def _point_layer(
    frame: Frame, view: BevView, z_range: tuple[float, float]
) -> UInt8[np.ndarray, "_H _W 3"]:
    width, height = view.size
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    order = np.argsort(frame.points[:, 2], kind="stable")  # higher points drawn last, on top
    points = frame.points[order].astype(np.float64)
    pixels: Int[np.ndarray, "N 2"] = np.floor(view.to_pixels(points[:, :2])).astype(np.int64)
    col, row = pixels[:, 0], pixels[:, 1]
    keep = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    image[pixels[keep, 1], pixels[keep, 0]] = height_colours(points[keep, 2], z_range)
    return image


def _dashed_polygon(
    draw: ImageDraw.ImageDraw, polygon: Float[np.ndarray, "V 2"], view: BevView, colour: tuple
) -> None:
    """Outline a polygon with dashes of ``_DASH`` metres (PIL has no dashed lines)."""
    for start, end in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        pieces = max(int(np.linalg.norm(end - start) / _DASH), 1)
        ts = np.linspace(0.0, 1.0, pieces + 1)
        for a, b in zip(ts[0::2], ts[1::2], strict=False):
            dash = np.stack([start + a * (end - start), start + b * (end - start)])
            segment = view.to_pixels(dash)
            draw.line([tuple(p) for p in segment], fill=colour, width=2)


def _solid_polygon(
    draw: ImageDraw.ImageDraw, polygon: Float[np.ndarray, "V 2"], view: BevView, colour: tuple
) -> None:
    pixels = [tuple(p) for p in view.to_pixels(polygon)]
    draw.line([*pixels, pixels[0]], fill=colour, width=2)


def _heading(draw: ImageDraw.ImageDraw, box: Float[np.ndarray, " 7"], view: BevView) -> None:
    front = box[:2] + 0.5 * box[3] * np.array([np.cos(box[6]), np.sin(box[6])])
    draw.line([tuple(p) for p in view.to_pixels(np.stack([box[:2], front]))], fill=COMPLETE_COLOUR)


def render_bev(
    frame: Frame,
    path: str | Path,
    *,
    metres_per_pixel: float = 0.1,
    view: BevView | None = None,
    z_range: tuple[float, float] = (-2.5, 1.5),
) -> BevView:
    """Write the BEV picture of ``frame`` as a PNG and return the window it shows."""
    view = view or default_view(frame, metres_per_pixel)
    image = Image.fromarray(_point_layer(frame, view, z_range))
    draw = ImageDraw.Draw(image)
    for inst in frame.instances:
        if inst.footprint_kind == "complete":
            _solid_polygon(draw, inst.footprint, view, COMPLETE_COLOUR)
        else:
            _dashed_polygon(draw, inst.footprint, view, OBSERVED_COLOUR)
        if inst.observed_footprint is not None:
            _dashed_polygon(draw, inst.observed_footprint, view, OBSERVED_COLOUR)
        _heading(draw, inst.box, view)
    draw.text((8, 8), "solid orange: complete footprint", fill=COMPLETE_COLOUR)
    draw.text((8, 22), "dashed magenta: observed footprint", fill=OBSERVED_COLOUR)
    image.save(Path(path), format="PNG")
    return view
