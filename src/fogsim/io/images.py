"""Reading and writing images (PNG, JPEG, ...) with OpenCV; RGB order in fogsim, atomic writes.

Every image read is guarded against decompression bombs (a small file that declares a huge
image): the header is read first (Pillow reads only the header) and an image larger than the pixel
limit is refused before anything is decoded. The limit, in pixels (width x height), is, in order:

* the ``max_pixels=`` keyword of the readers (``0`` = no limit);
* the environment variable ``FOGSIM_MAX_IMAGE_PIXELS`` (an integer; ``0`` = no limit);
* :data:`MAX_IMAGE_PIXELS`, 100 megapixels (Cityscapes frames are 2 MP, 8K UHD is 33 MP).

Formats whose header Pillow cannot read are decoded first and checked after decoding (OpenCV's
own limit of 2^30 pixels still applies to them).
"""

from __future__ import annotations

import os
import re
import stat
import warnings
from pathlib import Path

import numpy as np

from fogsim.errors import FogsimInputError
from fogsim.io.atomic import atomic_path, check_not_a_folder_name
from fogsim.io.native_output import DecoderWarning, native_output

#: Default largest image fogsim decodes, in pixels (width x height): 100 megapixels.
MAX_IMAGE_PIXELS = 100_000_000
#: Environment variable that overrides :data:`MAX_IMAGE_PIXELS` (an integer, 0 = no limit).
MAX_IMAGE_PIXELS_ENV = "FOGSIM_MAX_IMAGE_PIXELS"


def _cv2():
    import cv2

    return cv2


def _existing(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path if it is an existing regular file (inputs are read twice: header, data)."""
    if str(path) == "":
        raise FogsimInputError(f"{what}: empty file name")
    p = Path(path)
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise FogsimInputError(f"{p}: {what} file not found") from None
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if stat.S_ISDIR(mode):
        raise FogsimInputError(f"{p}: {what}: expected a file, found a directory")
    if not stat.S_ISREG(mode):
        raise FogsimInputError(f"{p}: {what}: expected a regular file, found {file_kind(mode)}")
    return p


def file_kind(mode: int) -> str:
    """What a non-regular file is, for messages: "a character device", "a FIFO", ... (``mode``:
    ``os.stat(...).st_mode``)."""
    return ("a directory" if stat.S_ISDIR(mode) else "a character device" if stat.S_ISCHR(mode)
            else "a block device" if stat.S_ISBLK(mode) else "a FIFO" if stat.S_ISFIFO(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")


def max_image_pixels(max_pixels: int | None = None) -> int | None:
    """The pixel limit in force: ``max_pixels`` if given, else ``$FOGSIM_MAX_IMAGE_PIXELS``, else
    :data:`MAX_IMAGE_PIXELS`. Returns ``None`` for "no limit" (a limit of 0)."""
    if max_pixels is not None:
        if isinstance(max_pixels, bool) or not isinstance(max_pixels, (int, np.integer)) or max_pixels < 0:
            raise FogsimInputError(f"max_pixels={max_pixels!r}: expected an integer >= 0 "
                                   "(pixels; 0 = no limit)")
        return int(max_pixels) or None
    text = os.environ.get(MAX_IMAGE_PIXELS_ENV)
    if text is None or not text.strip():
        return MAX_IMAGE_PIXELS
    try:
        v = int(text.strip())
    except ValueError:
        raise FogsimInputError(f"{MAX_IMAGE_PIXELS_ENV}={text!r}: expected an integer number of "
                               "pixels >= 0 (0 = no limit)") from None
    if v < 0:
        raise FogsimInputError(f"{MAX_IMAGE_PIXELS_ENV}={text!r}: expected an integer number of "
                               "pixels >= 0 (0 = no limit)")
    return v or None


def image_header_size(path) -> tuple[int, int] | int | None:
    """(width, height) from the image header only (no decoding), through Pillow; ``path`` is a
    path or a binary file object.

    Returns ``None`` when Pillow cannot identify the file (e.g. EXR, or Pillow missing), and a
    pixel count (an ``int``) when Pillow refused the header as a decompression bomb (it gives the
    pixel count but not the dimensions).
    """
    try:
        from PIL import Image, UnidentifiedImageError
    except ImportError:  # pragma: no cover - Pillow comes with scikit-image
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # DecompressionBombWarning: fogsim applies its own limit
        try:
            with Image.open(path) as im:
                w, h = im.size
                return int(w), int(h)
        except Image.DecompressionBombError as exc:
            m = re.search(r"\((\d+) pixels\)", str(exc))
            limit = Image.MAX_IMAGE_PIXELS or 0
            return int(m.group(1)) if m else 2 * int(limit) + 1
        except (UnidentifiedImageError, OSError, SyntaxError, ValueError, TypeError, IndexError,
                EOFError, KeyError, AttributeError, NotImplementedError, OverflowError,
                MemoryError, RecursionError):
            return None
        except Exception:  # noqa: BLE001 - a plugin's own exception on a corrupt header
            return None


def check_image_pixels(path: str | os.PathLike[str], what: str, size: tuple[int, int] | int,
                       max_pixels: int | None = None) -> None:
    """Refuse an image of ``size`` ((width, height) or a pixel count) over the pixel limit."""
    limit = max_image_pixels(max_pixels)
    if limit is None:
        return
    if isinstance(size, tuple):
        n = int(size[0]) * int(size[1])
        dims = f"{int(size[0])}x{int(size[1])} = "
    else:
        n, dims = int(size), ""
    if n > limit:
        raise FogsimInputError(
            f"{path}: {what} declares {dims}{n / 1e6:.4g} megapixels, over the limit of "
            f"{limit / 1e6:.4g} megapixels (a possible decompression bomb; raise the limit with "
            f"{MAX_IMAGE_PIXELS_ENV}=N or max_pixels=N if the image is genuine)")


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_png_structure(p: Path, data: np.ndarray, what: str) -> tuple[bool, bool]:
    """Walk the chunks of a PNG held in memory (no decompression): IHDR first, every chunk
    complete with a matching CRC, up to IEND; returns whether it has an ``eXIf`` chunk and
    whether it has a ``tRNS`` chunk (palette or colour-key transparency). Catches truncated and
    corrupt files with a precise message before libpng sees them."""
    import zlib

    buf = memoryview(data)
    n = len(buf)
    pos, first, saw_exif, saw_trns = 8, True, False, False
    while True:
        if pos + 12 > n:
            raise FogsimInputError(f"{p}: cannot decode {what}: truncated PNG (ends after {n} bytes, "
                                   "before its IEND chunk)")
        length = int.from_bytes(buf[pos:pos + 4], "big")
        kind = bytes(buf[pos + 4:pos + 8])
        label = kind.decode("latin-1") if kind.isalpha() else repr(kind)
        end = pos + 12 + length
        if length > 0x7FFFFFFF or end > n:
            raise FogsimInputError(f"{p}: cannot decode {what}: truncated PNG (chunk {label} of "
                                   f"{length} bytes is cut short at {n} bytes)")
        if first and kind != b"IHDR":
            raise FogsimInputError(f"{p}: cannot decode {what}: corrupt PNG (first chunk is {label}, "
                                   "not IHDR)")
        first = False
        if zlib.crc32(buf[pos + 4:end - 4]) != int.from_bytes(buf[end - 4:end], "big"):
            raise FogsimInputError(f"{p}: cannot decode {what}: corrupt PNG (CRC error in chunk "
                                   f"{label} at byte {pos})")
        if kind == b"IEND":
            return saw_exif, saw_trns
        saw_exif = saw_exif or kind == b"eXIf"
        saw_trns = saw_trns or kind == b"tRNS"
        pos = end


def _imdecode_quiet(data: np.ndarray):
    """cv2.imdecode with OpenCV's own log lines silenced (fogsim reports the failure itself)."""
    cv2 = _cv2()
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    old = None
    if logging is not None:
        try:
            old = logging.getLogLevel()
            logging.setLogLevel(logging.LOG_LEVEL_SILENT)
        except Exception:  # noqa: BLE001 - an OpenCV build without the logging API
            old = None
    try:
        return cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    except cv2.error:  # OpenCV's own size limit, or a decoder failure
        return None
    finally:
        if old is not None:
            logging.setLogLevel(old)


def read_image_raw(path: str | os.PathLike[str], what: str = "image", *,
                   max_pixels: int | None = None, scale_maxval: bool = False) -> np.ndarray:
    """Read an image file unchanged (any bit depth); colour images are returned in RGB order.

    The header is checked against the pixel limit (see the module docstring; ``max_pixels=``
    overrides it, 0 = no limit) before the image is decoded; a PNG's chunk structure and CRCs are
    checked too (a truncated or corrupt PNG is refused with a precise message). The EXIF
    orientation tag is applied, so the array is the image as viewers display it (OpenCV's
    ``IMREAD_UNCHANGED`` ignores it). A grey image is returned as (H, W), with or without an
    alpha channel (OpenCV expands a grey + alpha PNG to four channels); a colour image as
    (H, W, 3). An alpha channel, or a palette's or colour key's transparency, is dropped with
    one :class:`AlphaChannelWarning` naming the file; only an alpha the file really has is
    warned about (the header says so: PNG colour type and ``tRNS``, Pillow's mode elsewhere), not
    the fourth channel OpenCV makes of a CMYK TIFF. What libpng, libjpeg or libtiff print about
    a damaged file goes into the one-line error, or into one :class:`DecoderWarning` when the
    image still decodes.

    Parameters
    ----------
    scale_maxval : bool
        Read the file as a picture: a Netpbm image (PGM/PPM ``P2``/``P3``/``P5``/``P6``, PAM
        ``P7``) stores its white level ``maxval`` in its header, and is scaled to the full range
        of its dtype, ``v' = round(v * full / maxval)`` with ``full = 255`` (uint8) for
        ``maxval <= 255`` and ``65535`` (uint16) above, as viewers and Pillow show it (a
        12-bit PGM of maxval 4095 becomes 16-bit white at 65535); a sample above ``maxval`` is
        refused. False (default): the values as stored, for label maps, masks and other codes
        (OpenCV itself scales ASCII ``P2``/``P3`` files of ``maxval < 255``, rounding down).
        Other formats have no such header and are the same either way.
    """
    p = _existing(path, what)
    max_image_pixels(max_pixels)  # a bad limit is refused before any read
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except OSError as exc:
        raise FogsimInputError(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if data.size == 0:
        raise FogsimInputError(f"{p}: cannot decode {what}: the file is empty")
    size = image_header_size(p)
    if size is not None:
        check_image_pixels(p, what, size, max_pixels)
    png = data[:8].tobytes() == _PNG_SIGNATURE
    exif_chunk, trns = _check_png_structure(p, data, what) if png else (False, False)
    # libpng ("Not enough image data"), libjpeg ("Corrupt JPEG data: ...") and libtiff print on
    # stderr themselves: caught here and reported in one line
    with native_output() as said:
        img = _imdecode_quiet(data)
    if img is None:
        why = f": {said.line()}" if said.text.strip() else ""
        raise FogsimInputError(f"{p}: cannot decode {what} (corrupt or unsupported format{why})")
    if said.text.strip():
        if png and all(x.startswith("libpng warning:") for x in said.text.strip().splitlines()):
            warnings.warn(f"{p}: the PNG decoder warned (the {what} was decoded): {said.line()}",
                          DecoderWarning, stacklevel=2)
        else:
            warnings.warn(f"{p}: the decoder reported damage, the {what} may be corrupt: "
                          f"{said.line()}", DecoderWarning, stacklevel=2)
    if size is None:  # the header could not be read: check what was decoded
        check_image_pixels(p, what, (img.shape[1], img.shape[0]), max_pixels)
    tiff = data[:4].tobytes() in _TIFF_SIGNATURES
    # libtiff's RGBA reader (OpenCV's 8-bit path) premultiplies unassociated alpha: (200, 100, 50)
    # at alpha 128 came back (100, 50, 25); Pillow's "RGBA" mode keeps the stored colours
    if (tiff and img.dtype == np.uint8 and _channels(img) == 4
            and (_pillow_layout(p) or ("",))[0] == "RGBA"):
        if exif_orientation(p) == 1:
            img = _pillow_bgra(p, what)
        else:  # Pillow misreads oriented TIFFs; OpenCV turned it: undo the premultiplication
            img = _unpremultiply_bgra(img)
    if size is not None and (not png or exif_chunk):  # a PNG without an eXIf chunk has no tag
        orientation = exif_orientation(p)
        if orientation != 1 and not (tiff and _decoder_orients_tiff(img.dtype, _channels(img))):
            img = apply_exif_orientation(img, orientation)
    if scale_maxval:
        img = _scale_netpbm(p, data, img, what)
    grey, alpha = _layout(p, data, img, png, trns, tiff)
    if alpha:
        warnings.warn(f"{p}: its alpha channel is ignored (only its grey or colour values are "
                      "read)", AlphaChannelWarning, stacklevel=2)
    if img.ndim == 3:
        if img.shape[2] in (1, 2) or (grey and _equal_colour_channels(img)):
            img = img[..., 0]  # grey (+ alpha), also as OpenCV's BGR(A) expansion of it
        else:
            img = img[..., :3][..., ::-1]
    return np.ascontiguousarray(img)


def _pillow_bgra(p: Path, what: str) -> np.ndarray:
    """An 8-bit RGBA TIFF with unassociated alpha and no Orientation tag as stored (H, W, 4) in
    OpenCV's BGRA order, decoded by Pillow (which, unlike libtiff's RGBA reader, does not
    premultiply the colours by the alpha)."""
    from PIL import Image

    try:
        with Image.open(p) as im:
            rgba = np.asarray(im.convert("RGBA") if im.mode != "RGBA" else im)
    except Exception as exc:  # noqa: BLE001 - OpenCV decoded it; Pillow could not
        raise FogsimInputError(f"{p}: cannot decode {what} (its RGBA colours: {exc})") from None
    return np.ascontiguousarray(rgba[..., [2, 1, 0, 3]])


def _unpremultiply_bgra(img: np.ndarray) -> np.ndarray:
    """Colours divided by their alpha (8-bit BGRA, libtiff's premultiplied RGBA of an
    unassociated-alpha TIFF): the stored colours to within one code where alpha < 255 (the
    premultiplication rounded), exact at alpha 255; alpha 0 keeps colour 0."""
    out = img.copy()
    a = img[..., 3:4].astype(np.float64)
    c = img[..., :3].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        straight = np.where(a > 0, np.rint(c * 255.0 / np.maximum(a, 1.0)), 0.0)
    out[..., :3] = np.clip(straight, 0, 255).astype(np.uint8)
    return out


def _equal_colour_channels(img: np.ndarray) -> bool:
    """Whether the first three channels of an (H, W, C >= 3) image are equal (a grey image that
    the decoder expanded to BGR(A)); a header that says grey over distinct channels is not
    trusted, the colours are kept."""
    return bool(np.array_equal(img[..., 0], img[..., 1]) and np.array_equal(img[..., 0], img[..., 2]))


#: Pillow modes of images with an alpha channel (a palette's or colour key's transparency shows
#: as ``"transparency"`` in the image's ``info`` instead).
_ALPHA_MODES = frozenset({"LA", "La", "PA", "RGBA", "RGBa"})
#: Pillow modes of grey images (with or without alpha).
_GREY_MODES = frozenset({"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F"})


def _pillow_layout(path: Path) -> tuple[str, bool] | None:
    """(mode, transparency) of an image file from its header through Pillow: Pillow's mode
    (``"RGBA"``, ``"LA"``, ``"CMYK"``, ...) and whether ``info`` states a transparency; None where
    Pillow cannot read the header."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with scikit-image
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with Image.open(path) as im:
                return str(im.mode), "transparency" in im.info
        except Exception:  # noqa: BLE001 - not identified, or a corrupt header: unknown
            return None


def _layout(p: Path, data: np.ndarray, img: np.ndarray, png: bool, trns: bool,
            tiff: bool) -> tuple[bool, bool]:
    """(grey, alpha) of a decoded image file, from its header where it tells: a PNG's colour
    type (byte 25 of the file, in IHDR: 0 grey, 2 RGB, 3 palette, 4 grey + alpha, 6 RGBA) and
    ``tRNS`` chunk; elsewhere Pillow's mode (asked only where OpenCV returned 2 or 4 channels,
    or for a TIFF, whose alpha OpenCV may drop); else OpenCV's channel count (2 and 4 hold an
    alpha)."""
    channels = _channels(img)
    if png and data.size > 25:
        colour_type = int(data[25])
        return colour_type in (0, 4), colour_type in (4, 6) or trns
    layout = _pillow_layout(p) if channels in (2, 4) or tiff else None
    if layout is None:
        return channels in (1, 2), channels in (2, 4)
    mode, transparency = layout
    return mode in _GREY_MODES, mode in _ALPHA_MODES or transparency


_NETPBM_MAGICS = (b"P2", b"P3", b"P5", b"P6", b"P7")
_NETPBM_PROBES: dict[tuple[bytes, bool], str] = {}


def _netpbm_maxval(data: bytes | np.ndarray) -> tuple[bytes, int] | None:
    """(magic, maxval) from the header of a Netpbm file held in memory: PGM/PPM (``P2``, ``P3``,
    ``P5``, ``P6``: magic, width, height, maxval, separated by whitespace, ``#`` comments to the end
    of a line) or PAM (``P7``: a ``MAXVAL`` line before ``ENDHDR``); None for any other file, a
    bitmap (``P1``/``P4``, no maxval) or a header that does not parse."""
    head = bytes(memoryview(data)[:4096])
    magic = head[:2]
    if magic not in _NETPBM_MAGICS or len(head) < 3 or not head[2:3].isspace():
        return None
    if magic == b"P7":
        for line in head.split(b"\n")[1:]:
            words = line.split(b"#", 1)[0].split()
            if words[:1] == [b"ENDHDR"]:
                return None
            if len(words) == 2 and words[0] == b"MAXVAL" and words[1].isdigit():
                return magic, int(words[1])
        return None
    tokens = b" ".join(line.split(b"#", 1)[0] for line in head[2:].split(b"\n")).split()
    if len(tokens) < 3 or not all(t.isdigit() for t in tokens[:3]):
        return None
    return magic, int(tokens[2])


def _netpbm_bytes(magic: bytes, maxval: int, values: list[int]) -> bytes:
    """A one-row Netpbm file of grey ``values`` (every channel alike) with ``maxval``."""
    depth = 3 if magic in (b"P3", b"P6") else 1
    samples = [v for v in values for _ in range(depth)]
    if magic in (b"P2", b"P3"):
        text = " ".join(map(str, samples))
        return magic + f"\n{len(values)} 1\n{maxval}\n{text}\n".encode()
    pixels = np.asarray(samples, ">u2" if maxval > 255 else np.uint8).tobytes()
    if magic == b"P7":
        return (f"P7\nWIDTH {len(values)}\nHEIGHT 1\nDEPTH 1\nMAXVAL {maxval}\n"
                "TUPLTYPE GRAYSCALE\nENDHDR\n").encode() + pixels
    return magic + f"\n{len(values)} 1\n{maxval}\n".encode() + pixels


def _netpbm_decoding(magic: bytes, wide: bool) -> str:
    """How OpenCV decodes a Netpbm file of this ``magic`` and width (``wide``: maxval > 255,
    16-bit): ``"raw"`` (the stored values), ``"floor"`` (already scaled to the full range,
    rounded down: OpenCV's ASCII files of maxval < 255) or ``"other"``; found once by decoding
    a small file (decoders differ between OpenCV builds)."""
    key = (magic, wide)
    if key not in _NETPBM_PROBES:
        maxval, full = (1000, 65535) if wide else (7, 255)
        values = [0, 1, 2, 3, 4, 5, 6, 7] if not wide else [0, 1, 3, 499, 500, 501, 999, 1000]
        got = _imdecode_quiet(np.frombuffer(_netpbm_bytes(magic, maxval, values), np.uint8))
        got = None if got is None else np.asarray(got).reshape(-1, _channels(got))[:, 0]
        v = np.asarray(values, np.int64)
        if got is not None and np.array_equal(got, v):
            _NETPBM_PROBES[key] = "raw"
        elif got is not None and np.array_equal(got, v * full // maxval):
            _NETPBM_PROBES[key] = "floor"
        else:
            _NETPBM_PROBES[key] = "other"
    return _NETPBM_PROBES[key]


def _scale_netpbm(p: Path, data: np.ndarray, img: np.ndarray, what: str) -> np.ndarray:
    """``img`` decoded from a Netpbm file scaled from its header's maxval to the full range of
    its dtype (see :func:`read_image_raw`, ``scale_maxval``); any other image unchanged."""
    header = _netpbm_maxval(data)
    if header is None or img.dtype not in (np.uint8, np.uint16):
        return img
    magic, maxval = header
    full = 255 if maxval <= 255 else 65535
    if not 1 <= maxval <= 65535 or maxval == full or img.dtype != (np.uint8 if full == 255 else np.uint16):
        return img  # nothing to scale, or not what OpenCV makes of this maxval
    how = _netpbm_decoding(magic, full == 65535)
    v = img.astype(np.int64)
    if how == "floor":  # undo OpenCV's floor(v * full / maxval): v = ceil(v' * maxval / full)
        v = (v * maxval + full - 1) // full
    elif how != "raw":
        return img
    top = int(v.max()) if v.size else 0
    if top > maxval:
        raise FogsimInputError(f"{p}: {what} has sample values up to {top}, over the maxval {maxval} "
                               "its Netpbm header declares (a corrupt file)")
    return ((2 * v * full + maxval) // (2 * maxval)).astype(img.dtype)


class AlphaChannelWarning(UserWarning):
    """An image's alpha channel was dropped on reading (once per file)."""


#: EXIF orientation tag (0x0112) -> how to turn the stored pixels into the displayed ones.
_EXIF_ORIENTATION_TAG = 0x0112


_TIFF_SIGNATURES = (b"II*\x00", b"MM\x00*")
_TIFF_PROBES: dict[tuple[str, int], bool] = {}


def _channels(img: np.ndarray) -> int:
    return 1 if img.ndim == 2 else int(img.shape[2])


def _decoder_orients_tiff(dtype: np.dtype, channels: int) -> bool:
    """Whether OpenCV's TIFF decoder applies the TIFF Orientation tag itself, for images of this
    dtype and channel count (found once by decoding a small TIFF of orientation 6 that Pillow
    writes; libtiff-based decoders differ between OpenCV builds and sample formats, and
    ``IMREAD_IGNORE_ORIENTATION`` does not reach the TIFF decoder). Applied twice, the tag turns
    an image and its depth map by 180 degrees."""
    key = (np.dtype(dtype).str, channels)
    if key not in _TIFF_PROBES:
        _TIFF_PROBES[key] = _probe_tiff_orientation(np.dtype(dtype), channels)
    return _TIFF_PROBES[key]


def _probe_tiff_orientation(dtype: np.dtype, channels: int) -> bool:
    import io

    from PIL import Image

    writable = {(np.dtype(np.uint8), 1), (np.dtype(np.uint8), 3), (np.dtype(np.uint8), 4),
                (np.dtype(np.uint16), 1), (np.dtype(np.int32), 1), (np.dtype(np.float32), 1)}
    if (dtype, channels) not in writable:  # one Pillow cannot write: probe the 8-bit grey one
        dtype, channels = np.dtype(np.uint8), 1
    stored = (np.arange(6).reshape(2, 3) * 7 + 1).astype(dtype)
    if channels > 1:
        stored = np.repeat(stored[..., None], channels, axis=2)
        stored[..., 0] += 1  # channels differ, so a channel swap cannot hide the orientation
        if channels == 4:
            stored[..., 3] = 255  # opaque: a decoder may premultiply by alpha
    exif = Image.Exif()
    exif[_EXIF_ORIENTATION_TAG] = 6
    buf = io.BytesIO()
    try:
        Image.fromarray(stored).save(buf, format="TIFF", exif=exif)
    except (ValueError, TypeError, OSError):  # pragma: no cover - a Pillow without this mode
        return True
    got = _imdecode_quiet(np.frombuffer(buf.getvalue(), dtype=np.uint8))
    if got is None:
        return True  # OpenCV cannot decode it: the images it can decode are not turned twice
    if got.ndim == 3:
        got = got[..., ::-1] if channels >= 3 else got[..., 0]
        if channels == 4:
            got = got[..., [1, 2, 3, 0]]
    return got.shape[:2] == (3, 2) and np.array_equal(got, np.rot90(stored, k=-1))


def exif_orientation(path: str | os.PathLike[str]) -> int:
    """The EXIF orientation (1-8) of an image file, read from its header through Pillow; 1
    (as stored) when the file has none, Pillow cannot read it, or the value is not 1-8 (viewers
    ignore such values too)."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with scikit-image
        return 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            with Image.open(path) as im:
                v = im.getexif().get(_EXIF_ORIENTATION_TAG, 1)
        except Exception:  # noqa: BLE001 - an unreadable or corrupt EXIF block: no orientation
            return 1
    if isinstance(v, (tuple, list)) and len(v) == 1:
        v = v[0]
    return int(v) if isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 8 else 1


def apply_exif_orientation(img: np.ndarray, orientation: int) -> np.ndarray:
    """Turn an (H, W[, C]) array stored with EXIF ``orientation`` into the orientation viewers
    display (as Pillow's ``ImageOps.exif_transpose``); 1 returns it unchanged."""
    if orientation == 2:
        return img[:, ::-1]
    if orientation == 3:
        return img[::-1, ::-1]
    if orientation == 4:
        return img[::-1]
    if orientation == 5:
        return np.swapaxes(img, 0, 1)
    if orientation == 6:
        return np.rot90(img, k=-1)
    if orientation == 7:
        return np.swapaxes(img, 0, 1)[::-1, ::-1]
    if orientation == 8:
        return np.rot90(img, k=1)
    return img


def read_rgb(path: str | os.PathLike[str], what: str = "image", *,
             max_pixels: int | None = None) -> np.ndarray:
    """Read an 8-bit RGB image (H, W, 3) uint8 (grey images are expanded to 3 channels, an alpha
    channel is dropped); ``max_pixels`` as in :func:`read_image_raw`. A picture: a Netpbm file is
    scaled by its header's maxval (:func:`read_image_raw` with ``scale_maxval=True``)."""
    img = read_image_raw(path, what, max_pixels=max_pixels, scale_maxval=True)
    if img.dtype != np.uint8:
        raise FogsimInputError(f"{path}: expected an 8-bit {what}, got {img.dtype} "
                               f"({img.dtype.itemsize * 8}-bit); convert it to 8 bits per channel")
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    return img


def has_image_writer(path: str | os.PathLike[str]) -> bool:
    """True when OpenCV can encode an image with the suffix of ``path``."""
    cv2 = _cv2()
    ext = Path(path).suffix or ".png"
    try:
        return bool(cv2.haveImageWriter("x" + ext))
    except cv2.error:
        return False


#: Suffixes whose OpenCV encoder stores 16 bits per channel; every other encoder (JPEG, WebP,
#: BMP, ...) would silently cut a uint16 image to 8 bits, so :func:`write_image` refuses it.
UINT16_SUFFIXES = (".png", ".tif", ".tiff", ".pgm", ".ppm", ".pnm")


def write_image(path: str | os.PathLike[str], image: np.ndarray) -> Path:
    """Write a uint8/uint16 image atomically: (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA
    (alpha last; for a format with an alpha channel, e.g. PNG), in RGB(A) order as the readers
    return it. The format comes from the suffix; a uint16 image only to a format that keeps 16
    bits (:data:`UINT16_SUFFIXES`). A name ending in a path separator (``out.png/``) is refused."""
    cv2 = _cv2()
    check_not_a_folder_name(path, None)
    a = np.asarray(image)
    if a.dtype not in (np.uint8, np.uint16):
        raise FogsimInputError(f"{path}: can only write uint8 or uint16 images, got {a.dtype}")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))):
        raise FogsimInputError(f"{path}: expected an (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA "
                               f"image, got shape {a.shape}")
    if a.ndim == 3:  # OpenCV writes BGR(A): the colour channels reversed, alpha stays last
        a = a[..., [2, 1, 0, 3]] if a.shape[2] == 4 else a[..., ::-1]
    ext = Path(path).suffix or ".png"
    if a.dtype == np.uint16 and ext.lower() not in UINT16_SUFFIXES:
        raise FogsimInputError(f"{path}: a 16-bit image cannot be stored as {ext!r} (its encoder "
                               "keeps only 8 bits); use .png or .tif")
    try:
        ok, buf = cv2.imencode(ext, np.ascontiguousarray(a))
    except cv2.error:  # no encoder for this suffix, or one that refuses this dtype
        ok = False
    if not ok:
        raise FogsimInputError(f"{path}: cannot encode a {a.dtype} image with suffix {ext!r}")
    with atomic_path(path) as tmp:
        # through a Python file: numpy's tofile does not report a short final write (a full disk
        # or a file-size limit left an empty or truncated PNG under its final name)
        with open(tmp, "wb") as fh:
            fh.write(memoryview(buf))
    return Path(path)


def write_npy(path: str | os.PathLike[str], array: np.ndarray) -> Path:
    """Write a .npy file atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, np.asarray(array))
    return Path(path)


def _exr_why(p: Path, exc: BaseException, said) -> str:
    """The exception and what OpenEXR printed, as one line (its own copy of the path dropped)."""
    parts = [" ".join(str(exc).split()), said.line().replace(f"{p}: ", "")]
    return "; ".join(x for x in parts if x)


def read_exr_channels(path: str | os.PathLike[str], what: str = "EXR image", *,
                      max_pixels: int | None = None) -> dict[str, np.ndarray]:
    """Every channel of an OpenEXR file (``fogsim[exr]``) as ``{name: array}``.

    The one EXR reader of fogsim (depth maps and linear images): the data window is checked
    against the pixel limit (see the module docstring) before the pixels are read, and what
    OpenEXR prints on stdout/stderr about a corrupt file goes into the one-line
    :class:`FogsimInputError` (:mod:`fogsim.io.native_output`). OpenEXR groups R, G, B (A) into
    one ``"RGB"``/``"RGBA"`` (H, W, C) array; other channels are (H, W).
    """
    p = _existing(path, what)
    max_image_pixels(max_pixels)
    try:
        import OpenEXR
    except ImportError:  # pragma: no cover - depends on the environment
        from fogsim.errors import FogsimDependencyError

        raise FogsimDependencyError(f"{p}: reading EXR needs the OpenEXR package: "
                                    "pip install 'fogsim[exr]'") from None
    err = None
    with native_output() as said:
        try:
            with OpenEXR.File(str(p), header_only=True) as f:
                lo, hi = f.header()["dataWindow"]
                w, h = int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1
        except Exception as exc:  # noqa: BLE001 - not an EXR, corrupt header
            err = exc
    if err is not None:
        raise FogsimInputError(f"{p}: cannot read EXR header ({_exr_why(p, err, said)})") from None
    if w < 1 or h < 1:
        raise FogsimInputError(f"{p}: EXR data window is empty ({w}x{h})")
    check_image_pixels(p, what, (w, h), max_pixels)
    with native_output() as said:
        try:
            with OpenEXR.File(str(p)) as f:
                channels = {name: np.asarray(c.pixels) for name, c in f.channels().items()}
        except Exception as exc:  # noqa: BLE001 - corrupt pixel data
            err = exc
    if err is not None:
        raise FogsimInputError(f"{p}: cannot read EXR ({_exr_why(p, err, said)})") from None
    if said.text.strip():
        warnings.warn(f"{p}: OpenEXR reported damage, the {what} may be corrupt: {said.line()}",
                      DecoderWarning, stacklevel=2)
    return channels


def read_linear_rgb(path: str | os.PathLike[str], what: str = "linear image") -> np.ndarray:
    """Read a linear RGB image: OpenEXR (channels R, G, B; ``fogsim[exr]``) or ``.npy``/``.npz``
    (an (H, W, 3) float array; ``.npz``: its only array, or ``radiance``/``rgb``). float32 out."""
    p = _existing(path, what)
    ext = p.suffix.lower()
    if ext == ".exr":
        ch = read_exr_channels(p, what)
        if "RGB" in ch or "RGBA" in ch:
            a = ch["RGB" if "RGB" in ch else "RGBA"][..., :3]
        elif all(c in ch for c in "RGB"):
            a = np.stack([ch[c] for c in "RGB"], axis=-1)
        else:
            raise FogsimInputError(f"{p}: EXR has channels {sorted(ch)}; expected R, G, B")
    elif ext in (".npy", ".npz"):
        from fogsim.io.depth import read_array

        a, _ = read_array(p, what, keys=("radiance", "rgb"), key_option="the array name radiance or rgb (the one read)",
                          channels=(3,), plane=False)
    else:
        raise FogsimInputError(f"{p}: expected a linear image (.exr, .npy or .npz), got {ext!r} "
                               "(an 8-bit photo? use --unprocess)")
    a = np.asarray(a)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype.kind != "f":
        raise FogsimInputError(f"{p}: expected an (H, W, 3) float image, got {a.dtype} {a.shape}")
    if not np.all(np.isfinite(a)) or float(a.min()) < 0:
        raise FogsimInputError(f"{p}: expected finite radiance >= 0 (NaN, inf or negative values)")
    top = float(np.finfo(np.float32).max)
    if a.dtype.itemsize > 4 and float(a.max()) > top:
        raise FogsimInputError(f"{p}: radiance values up to {float(a.max()):.3g} exceed float32 (at "
                               f"most {top:.3g}); rescale them")
    return np.ascontiguousarray(a, dtype=np.float32)
