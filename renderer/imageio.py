"""Image files: OpenEXR (RGB float32), PNG (tone-mapped 8-bit sRGB preview) and ``.npy``.

Images are ``[H, W, 3]`` arrays of linear RGB radiance, row 0 at the top. Writing refuses
NaN and infinite values, and is atomic: the data go to a temporary file in the target's
folder that replaces the target only once it is complete, so a failed or interrupted
write leaves the old file (or no file), never half of one.

The PNG preview multiplies by ``2**exposure``, applies the sRGB transfer function, clamps
to [0, 1] and rounds to 8 bits. Reading a PNG inverts the transfer function, which gives
back the clamped, quantised preview, not the radiance.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

FORMATS = (".exr", ".png", ".npy")


def write_image(path: str | os.PathLike, image: np.ndarray, exposure: float = 0.0) -> Path:
    """Write ``image`` [H, W, 3] to ``path``; the suffix picks the format. Returns the path."""
    path = Path(path)
    suffix = _suffix(path)
    image = _checked(np.asarray(image), path)
    if suffix == ".png":
        encode = _png_writer(image, exposure)
    elif suffix == ".exr":
        encode = _exr_writer(image, path)
    else:
        encode = _npy_writer(image)
    _atomic(path, encode)
    return path


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image [H, W, 3] (float32 for EXR and PNG, as stored for ``.npy``)."""
    path = Path(path)
    suffix = _suffix(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such image file")
    if suffix == ".npy":
        image = np.load(path, allow_pickle=False)
    elif suffix == ".exr":
        image = _read_exr(path)
    else:
        from PIL import Image

        with Image.open(path) as png:
            encoded = np.asarray(png.convert("RGB"), dtype=np.float32) / 255.0
        image = srgb_to_linear(encoded)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{path}: expected an RGB image [H, W, 3], got shape {image.shape}")
    return image


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (OETF), applied to linear values."""
    linear = np.asarray(linear, dtype=np.float64)
    low = 12.92 * linear
    high = 1.055 * np.power(np.maximum(linear, 0.0031308), 1.0 / 2.4) - 0.055
    return np.where(linear <= 0.0031308, low, high)


def srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """The inverse of :func:`linear_to_srgb`."""
    encoded = np.asarray(encoded)
    low = encoded / 12.92
    high = np.power((np.maximum(encoded, 0.04045) + 0.055) / 1.055, 2.4)
    return np.where(encoded <= 0.04045, low, high).astype(encoded.dtype)


def to_png_bytes(image: np.ndarray, exposure: float = 0.0) -> np.ndarray:
    """The 8-bit sRGB preview of a linear image: exposure, OETF, clamp, round."""
    encoded = linear_to_srgb(np.asarray(image, dtype=np.float64) * 2.0**exposure)
    return np.round(np.clip(encoded, 0.0, 1.0) * 255.0).astype(np.uint8)


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown image format '{path.suffix}'; use one of {', '.join(FORMATS)}")
    return suffix


def _checked(image: np.ndarray, path: Path) -> np.ndarray:
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{path}: expected an RGB image [H, W, 3], got shape {image.shape}")
    if not np.issubdtype(image.dtype, np.floating):
        raise ValueError(f"{path}: expected a floating-point image, got dtype {image.dtype}")
    bad = ~np.isfinite(image)
    if bad.any():
        rows, cols = np.nonzero(bad.any(axis=2))
        raise ValueError(
            f"{path}: refusing to write an image with {int(bad.sum())} NaN or infinite values "
            f"(first at row {rows[0]}, column {cols[0]})"
        )
    return image


def _png_writer(image: np.ndarray, exposure: float):
    from PIL import Image

    if not np.isfinite(exposure):
        raise ValueError(f"exposure must be finite, got {exposure}")
    picture = Image.fromarray(to_png_bytes(image, exposure))
    return lambda temp: picture.save(temp, format="PNG")


def _exr_writer(image: np.ndarray, path: Path):
    import OpenEXR

    if np.max(np.abs(image)) > np.finfo(np.float32).max:
        raise ValueError(f"{path}: values beyond the float32 range cannot be written to OpenEXR")
    pixels = np.ascontiguousarray(image, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    return lambda temp: OpenEXR.File(header, {"RGB": pixels}).write(str(temp))


def _npy_writer(image: np.ndarray):
    def encode(temp: Path) -> None:
        with open(temp, "wb") as file:
            np.save(file, image, allow_pickle=False)

    return encode


def _atomic(path: Path, encode) -> None:
    """Run ``encode(temp_path)`` and move the result onto ``path`` only if it succeeded."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{path}: the folder {folder} does not exist")
    handle, temp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=folder)
    os.close(handle)
    temp = Path(temp_name)
    try:
        encode(temp)
        os.chmod(temp, 0o666 & ~_umask())  # mkstemp makes it private; give it a normal file's mode
        os.replace(temp, path)
    except BaseException:
        temp.unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    try:
        channels = OpenEXR.File(str(path)).channels()
    except Exception as exc:
        raise ValueError(f"{path}: cannot read OpenEXR file: {exc}") from None
    if "RGB" in channels:
        return np.asarray(channels["RGB"].pixels, dtype=np.float32)
    if "RGBA" in channels:
        return np.asarray(channels["RGBA"].pixels[..., :3], dtype=np.float32)
    if all(name in channels for name in "RGB"):
        return np.stack([np.asarray(channels[name].pixels, dtype=np.float32) for name in "RGB"], axis=2)
    raise ValueError(f"{path}: no R, G, B channels in the OpenEXR file (found {', '.join(channels)})")
