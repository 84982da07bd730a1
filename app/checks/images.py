"""PNG baselines for regression checks: checked headers, text-chunk metadata, decoding to RGB,
and the image comparison with its size-independent tolerance.

The comparison (:func:`image_difference`) asks what a person would notice, in units that do not
depend on the image size:

- a pixel of one image has *changed* when, in some channel, its value lies more than
  ``colour`` grey levels (of 255) outside the range of the other image's 3 × 3 neighbourhood
  around it — in both directions (A against B's neighbourhood, B against A's). A rasteriser
  that places a silhouette half a pixel elsewhere or blends an edge pixel differently changes
  nothing; a surface that moved by more than about a pixel, or a colour that changed, does;
- ``changed``: the changed pixels, in percent of the image's pixels;
- ``region``: the largest 8-connected area of changed pixels, in percent of the image's pixels.

A check passes when ``changed <= ImageTolerance.changed`` and ``region <=
ImageTolerance.region``. The defaults below were chosen by measurement on the sample bar
(``docs/QUALITY.md``, "Image tolerance"): the same session drawn by Mesa's other software
rasteriser (softpipe instead of llvmpipe: every silhouette differs by a pixel) gives at most
0.0025 % / 0.0017 % at 400 × 300 to 1600 × 1200, while moving every handle target by 0.5 % of
the bar's length (≈ 4 px at the tip at 800 × 600) gives 0.09–0.53 % / 0.04–0.52 % at
800 × 600 in the iso view (x, y or z). A change under about two pixels is forgiven (a 0.5 %
move at 400 × 300): finer changes are the mesh check's.

Baselines are read with their size checked from the header first (:func:`read_png`): nothing
larger than ``MAX_SIDE`` on a side is decoded, so a hostile 2³¹ × 1 or 60000 × 60000 PNG is one
sentence, not an abort or gigabytes of memory. Every colour type is decoded (greyscale, grey +
alpha, palette, RGB, RGBA; 8 or 16 bits) to 8-bit RGB, alpha composited over the white
background renders have, so a baseline is compared as what it shows.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from edgedeform.core.errors import EdgeDeformError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_SIDE = 10_000  # pixels; the largest image `render --size` makes
TEXT_PREFIX = "edgedeform."  # keywords of the metadata text chunks
CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # PNG colour type -> samples per pixel
DEPTHS = {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}


class ImageError(EdgeDeformError):
    """A baseline image cannot be used: missing, not a PNG, damaged, too large."""


@dataclass(frozen=True)
class ImageTolerance:
    """What an image check allows (module docstring); percentages of the image's pixels."""

    colour: float = 16.0  # grey levels (of 255) beyond the neighbourhood's range
    changed: float = 0.02  # % of the pixels that may change
    region: float = 0.01  # % of the pixels the largest connected change may cover

    def __post_init__(self) -> None:
        for name, high in (("colour", 255.0), ("changed", 100.0), ("region", 100.0)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and 0 <= value <= high):
                raise ImageError(f"the image tolerance {name!r} must be between 0 and {high:g}, "
                                 f"not {value!r}.")  # fmt: skip


@dataclass
class PngInfo:
    """A checked PNG's header and text chunks."""

    width: int
    height: int
    bit_depth: int
    colour_type: int
    interlaced: bool
    text: dict[str, str] = field(default_factory=dict)

    @property
    def size(self) -> tuple[int, int]:
        return self.width, self.height

    @property
    def metadata(self) -> dict[str, str]:
        """The edgedeform text chunks without their prefix (camera, size, session_sha256 …)."""
        return {k[len(TEXT_PREFIX):]: v for k, v in self.text.items() if k.startswith(TEXT_PREFIX)}


@dataclass
class ImageDiff:
    """The comparison of two same-sized images (module docstring)."""

    changed: float  # % of the pixels
    region: float  # % of the pixels, the largest connected changed area
    mask: np.ndarray  # (h, w) bool, the changed pixels
    region_box: tuple[int, int, int, int] | None  # (x0, y0, x1, y1) of the largest area

    def passes(self, tolerance: ImageTolerance) -> bool:
        return self.changed <= tolerance.changed and self.region <= tolerance.region


# -- reading ----------------------------------------------------------------------------------


def _chunks(data: bytes, path: Path):
    broken = ImageError(f"{path} is a truncated or corrupt PNG image.")
    offset = len(PNG_SIGNATURE)
    while True:
        if offset + 12 > len(data):
            raise broken
        length = int.from_bytes(data[offset : offset + 4], "big")
        kind = data[offset + 4 : offset + 8]
        body = data[offset + 8 : offset + 8 + length]
        crc = data[offset + 8 + length : offset + 12 + length]
        if len(crc) != 4 or zlib.crc32(kind + body) != int.from_bytes(crc, "big"):
            raise broken  # cut short (the CRC is missing or covers fewer bytes) or damaged
        yield kind, body
        offset += 12 + length
        if kind == b"IEND":
            return


def _text(kind: bytes, body: bytes) -> tuple[str, str] | None:
    """(keyword, text) of a tEXt or an uncompressed iTXt chunk; None for others."""
    if kind == b"tEXt" and b"\0" in body:
        key, value = body.split(b"\0", 1)
        return key.decode("latin-1"), value.decode("latin-1")
    if kind == b"iTXt":
        parts = body.split(b"\0", 2)
        if len(parts) == 3 and parts[1][:1] == b"\0":
            rest = parts[2].split(b"\0", 2)  # language tag, translated keyword, text
            if len(rest) == 3:
                return parts[0].decode("latin-1"), rest[2].decode("utf-8", "replace")
    return None


def read_png(path: str | os.PathLike, *, max_side: int = MAX_SIDE) -> PngInfo:
    """Check a PNG completely without decoding its pixels; its header and text chunks.

    In this order: the file exists and is a PNG; its IHDR's size is within ``max_side`` on a
    side (refused before anything is inflated); a valid colour type and bit depth; every
    chunk's length and CRC; IEND last; the image data inflates to exactly the size the header
    announces (inflated with that bound, so a zlib bomb stops there). VTK's and Pillow's PNG
    readers crash or allocate without bound on such files, so nothing reaches them unchecked.

    Raises
    ------
    ImageError
        One sentence naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageError(
            f"the baseline {path} does not exist; make it with: edgedeform render SESSION.json "
            f"-o {path}"
        )
    with open(path, "rb") as stream:
        head = stream.read(33)
        if not head.startswith(PNG_SIGNATURE) or head[12:16] != b"IHDR" or len(head) < 33:
            raise ImageError(f"{path} is not a PNG image.")
        width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        if width > max_side or height > max_side:
            raise ImageError(
                f"{path} is {width} x {height} pixels; baselines may be at most {max_side} "
                "pixels on a side."
            )
        data = head + stream.read()
    depth, colour, interlace = data[24], data[25], data[28]
    if width == 0 or height == 0 or depth not in DEPTHS.get(colour, ()) or interlace > 1:
        raise ImageError(f"{path} is a truncated or corrupt PNG image.")
    text: dict[str, str] = {}
    idat = []
    chunks = list(_chunks(data, path))
    for kind, body in chunks:
        if kind == b"IDAT":
            idat.append(body)
        else:
            entry = _text(kind, body)
            if entry is not None:
                text[entry[0]] = entry[1]
    channels = CHANNELS[colour]
    row = (width * channels * depth + 7) // 8
    if interlace:
        expected = _interlaced_size(width, height, channels * depth)
    else:
        expected = height * (1 + row)
    try:
        inflater = zlib.decompressobj()
        inflated = inflater.decompress(b"".join(idat), expected + 1)
    except zlib.error:
        raise ImageError(f"{path} is a truncated or corrupt PNG image.") from None
    complete = inflater.eof and len(inflated) == expected  # the stream ended, checksum and all
    if not idat or not complete or (colour == 3 and b"PLTE" not in {k for k, _ in chunks}):
        raise ImageError(f"{path} is a truncated or corrupt PNG image.")
    return PngInfo(width, height, depth, colour, bool(interlace), text)


def _interlaced_size(width: int, height: int, bits: int) -> int:
    """Bytes of Adam7-interlaced image data: each of the seven passes' rows plus filter bytes."""
    total = 0
    for x0, y0, dx, dy in ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4),
                           (0, 2, 2, 4), (1, 0, 2, 2), (0, 1, 1, 2)):  # fmt: skip
        w = (width - x0 + dx - 1) // dx if width > x0 else 0
        h = (height - y0 + dy - 1) // dy if height > y0 else 0
        if w and h:
            total += h * (1 + (w * bits + 7) // 8)
    return total


def png_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) of a PNG after :func:`read_png` checked all of it."""
    return read_png(path).size


def read_rgb(path: str | os.PathLike, info: PngInfo | None = None) -> np.ndarray:
    """The (height, width, 3) uint8 RGB pixels of a checked PNG, whatever its colour type.

    Greyscale becomes R = G = B; a palette is looked up; 16-bit samples keep their high byte
    (v >> 8, exact for 8-bit values stored as v · 257); alpha is composited over white, the
    background of every render (an opaque image is unchanged).
    """
    from PIL import Image

    info = info or read_png(path)
    # The size was checked (MAX_SIDE); Pillow's own bomb warning would only add a stray line.
    if Image.MAX_IMAGE_PIXELS is not None and Image.MAX_IMAGE_PIXELS < MAX_SIDE * MAX_SIDE:
        Image.MAX_IMAGE_PIXELS = MAX_SIDE * MAX_SIDE
    with Image.open(path) as image:
        image.load()
        if image.mode in ("I", "I;16", "I;16B", "I;16L"):  # 16-bit grey: Pillow keeps 16 bits
            grey = (np.asarray(image, dtype=np.uint32) >> 8).astype(np.uint8)
            rgba = np.dstack([grey, grey, grey, np.full_like(grey, 255)])
        else:
            rgba = np.asarray(image.convert("RGBA"), dtype=np.uint8)
    if rgba.shape[:2] != (info.height, info.width):
        raise ImageError(f"{path} decodes to another size than its header says.")
    alpha = rgba[:, :, 3:4].astype(np.float64) / 255.0
    rgb = rgba[:, :, :3].astype(np.float64) * alpha + 255.0 * (1.0 - alpha)
    return np.round(rgb).astype(np.uint8)


# -- metadata ---------------------------------------------------------------------------------


def _text_chunk(key: str, value: str) -> bytes:
    body = key.encode("latin-1") + b"\0" + value.encode("latin-1", "replace")
    return len(body).to_bytes(4, "big") + b"tEXt" + body + zlib.crc32(b"tEXt" + body).to_bytes(
        4, "big")  # fmt: skip


def with_text(data: bytes, metadata: dict[str, str]) -> bytes:
    """PNG bytes with edgedeform text chunks ``edgedeform.<key>`` = value placed after IHDR;
    earlier chunks of the same keys are dropped. Pixels are untouched (same IDAT bytes)."""
    if not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise ImageError("internal error: not PNG data")
    keys = {TEXT_PREFIX + k for k in metadata}
    end_of_header = len(PNG_SIGNATURE) + 12 + int.from_bytes(data[8:12], "big")
    out = [data[:end_of_header]]
    out += [_text_chunk(TEXT_PREFIX + k, str(v)) for k, v in metadata.items()]
    offset = end_of_header
    while offset + 12 <= len(data):
        length = int.from_bytes(data[offset : offset + 4], "big")
        chunk = data[offset : offset + 12 + length]
        entry = _text(chunk[4:8], chunk[8:-4])
        if entry is None or entry[0] not in keys:
            out.append(chunk)
        offset += 12 + length
    return b"".join(out)


def add_text(path: str | os.PathLike, metadata: dict[str, str]) -> None:
    """Rewrite the PNG file ``path`` in place with :func:`with_text` (used on temporary files)."""
    path = Path(path)
    path.write_bytes(with_text(path.read_bytes(), metadata))


def write_rgb(path: str | os.PathLike, rgb: np.ndarray, metadata: dict[str, str]) -> None:
    """Write (h, w, 3) uint8 pixels as an 8-bit RGB PNG with metadata (deterministic bytes)."""
    import io

    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8), "RGB").save(
        buffer, format="PNG", compress_level=6)  # fmt: skip
    Path(path).write_bytes(with_text(buffer.getvalue(), metadata))


# -- comparing --------------------------------------------------------------------------------


def _outside(a: np.ndarray, b: np.ndarray, colour: float) -> np.ndarray:
    """(h, w) bool: a channel of ``a`` lies more than ``colour`` outside ``b``'s 3×3 range."""
    from scipy import ndimage

    low = ndimage.minimum_filter(b, size=(3, 3, 1), mode="nearest").astype(np.int16)
    high = ndimage.maximum_filter(b, size=(3, 3, 1), mode="nearest").astype(np.int16)
    a = a.astype(np.int16)
    return ((a < low - colour) | (a > high + colour)).any(axis=2)


def image_difference(actual: np.ndarray, baseline: np.ndarray, colour: float) -> ImageDiff:
    """Compare two (h, w, 3) uint8 images as the module docstring says.

    changed = 100 · |C| / (h w), region = 100 · max_k |C_k| / (h w), where C is the set of
    pixels p with, for some channel c, A_c(p) ∉ [min_{N(p)} B_c − t, max_{N(p)} B_c + t] or the
    same with A and B swapped (N(p) the 3 × 3 neighbourhood, t = ``colour``) and C_k its
    8-connected components.
    """
    from scipy import ndimage

    if actual.shape != baseline.shape:
        raise ImageError(
            f"the images differ in size: {actual.shape[1]} x {actual.shape[0]} and "
            f"{baseline.shape[1]} x {baseline.shape[0]}."
        )
    mask = _outside(actual, baseline, colour) | _outside(baseline, actual, colour)
    pixels = mask.size
    labels, count = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    box = None
    region = 0
    if count:
        sizes = np.bincount(labels.ravel())[1:]
        biggest = int(np.argmax(sizes))
        region = int(sizes[biggest])
        rows, cols = ndimage.find_objects(labels)[biggest]
        box = (cols.start, rows.start, cols.stop - 1, rows.stop - 1)
    return ImageDiff(100.0 * int(mask.sum()) / pixels, 100.0 * region / pixels, mask, box)


HIGHLIGHT = (230, 0, 90)  # changed pixels: a strong magenta-red, readable over the dimmed render
BOX = (0, 90, 200)  # the largest changed area's frame


def diff_picture(actual: np.ndarray, diff: ImageDiff) -> np.ndarray:
    """A readable picture of a difference: the render dimmed to a pale grey, changed pixels
    highlighted and grown by one pixel (so a thin change shows at a glance), the largest
    changed area framed."""
    from scipy import ndimage

    grey = actual.astype(np.float64).mean(axis=2, keepdims=True)
    out = np.repeat(170.0 + grey / 255.0 * 80.0, 3, axis=2).astype(np.uint8)
    shown = ndimage.binary_dilation(diff.mask, structure=np.ones((3, 3), dtype=bool))
    out[shown] = HIGHLIGHT
    if diff.region_box is not None:
        h, w = diff.mask.shape
        x0, y0, x1, y1 = diff.region_box
        x0, y0, x1, y1 = max(x0 - 3, 0), max(y0 - 3, 0), min(x1 + 3, w - 1), min(y1 + 3, h - 1)
        out[y0, x0 : x1 + 1] = out[y1, x0 : x1 + 1] = BOX
        out[y0 : y1 + 1, x0] = out[y0 : y1 + 1, x1] = BOX
    return out
