"""Image files: round trips, the PNG preview's transfer function, refusal of bad data, atomicity."""

from __future__ import annotations

import os

import numpy as np
import pytest

from renderer import imageio
from renderer.compare import channel_means, compare, difference, relmse
from renderer.imageio import linear_to_srgb, read_image, srgb_to_linear, to_png_bytes, write_image


def sample_image(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.exponential(0.5, (7, 5, 3))


def test_exr_round_trip_is_float32_exact(tmp_path):
    image = sample_image()
    write_image(tmp_path / "a.exr", image)
    back = read_image(tmp_path / "a.exr")
    assert back.dtype == np.float32 and back.shape == (7, 5, 3)
    np.testing.assert_array_equal(back, image.astype(np.float32))


def test_exr_reads_the_shipped_reference():
    from renderer.scene.builtin import SCENES_DIR

    path = SCENES_DIR / "cornell-box" / "reference.npy"
    image = read_image(path)
    assert image.shape == (256, 256, 3) and image.dtype == np.float32


def test_npy_round_trip_keeps_dtype(tmp_path):
    for dtype in (np.float32, np.float64):
        image = sample_image().astype(dtype)
        write_image(tmp_path / "a.npy", image)
        back = read_image(tmp_path / "a.npy")
        assert back.dtype == dtype
        np.testing.assert_array_equal(back, image)


def test_png_is_srgb_clamped_8_bit(tmp_path):
    image = np.zeros((1, 4, 3))
    image[0, 0], image[0, 1], image[0, 2], image[0, 3] = 0.0, 0.0031308, 0.5, 3.0
    encoded = to_png_bytes(image)
    assert list(encoded[0, :, 0]) == [0, 10, 188, 255]  # 12.92 * 0.0031308 * 255 = 10.3; 0.5 -> 0.7354
    assert list(to_png_bytes(image, exposure=-1.0)[0, :, 0])[2] == 137  # 0.25 -> 0.5371
    write_image(tmp_path / "a.png", image)
    back = read_image(tmp_path / "a.png")
    np.testing.assert_allclose(back[0, :, 0], srgb_to_linear(encoded[0, :, 0] / 255.0), rtol=1e-6)
    from PIL import Image

    with Image.open(tmp_path / "a.png") as png:
        assert png.mode == "RGB" and png.size == (4, 1)


def test_srgb_transfer_functions_invert_each_other():
    values = np.linspace(0.0, 1.0, 1001)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(values)), values, atol=1e-12)
    assert linear_to_srgb(np.array(1.0)) == pytest.approx(1.0)
    assert linear_to_srgb(np.array(0.0031308)) == pytest.approx(0.04045, abs=1e-5)  # the two pieces meet


@pytest.mark.parametrize("suffix", [".exr", ".png", ".npy"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_refused_and_nothing_is_written(tmp_path, suffix, bad):
    image = sample_image()
    image[3, 2, 1] = bad
    target = tmp_path / f"out{suffix}"
    with pytest.raises(ValueError, match=r"1 NaN or infinite values \(first at row 3, column 2\)"):
        write_image(target, image)
    assert os.listdir(tmp_path) == []


def test_float32_overflow_is_refused_for_exr(tmp_path):
    image = sample_image()
    image[0, 0, 0] = 1e300
    with pytest.raises(ValueError, match="float32 range"):
        write_image(tmp_path / "a.exr", image)
    assert os.listdir(tmp_path) == []


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "a.npy"
    write_image(target, sample_image(1))
    before = target.read_bytes()

    def broken_save(file, array, allow_pickle):
        file.write(b"half of a file")
        raise OSError("disk full")

    monkeypatch.setattr(imageio.np, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        write_image(target, sample_image(2))
    assert target.read_bytes() == before
    assert os.listdir(tmp_path) == ["a.npy"]


def test_written_file_has_an_ordinary_mode(tmp_path):
    target = write_image(tmp_path / "a.npy", sample_image())
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown image format '.jpg'"):
        write_image(tmp_path / "a.jpg", sample_image())
    with pytest.raises(ValueError, match=r"expected an RGB image \[H, W, 3\], got shape \(4, 4\)"):
        write_image(tmp_path / "a.exr", np.zeros((4, 4)))
    with pytest.raises(ValueError, match="floating-point"):
        write_image(tmp_path / "a.npy", np.zeros((2, 2, 3), dtype=np.int64))
    with pytest.raises(ValueError, match="does not exist"):
        write_image(tmp_path / "no" / "a.npy", sample_image())
    with pytest.raises(ValueError, match="no such image file"):
        read_image(tmp_path / "absent.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr")
    with pytest.raises(ValueError, match="cannot read OpenEXR"):
        read_image(tmp_path / "junk.exr")


def test_relmse_channel_means_and_difference():
    reference = np.full((2, 2, 3), 0.1)
    image = reference.copy()
    image[0, 0, 0] = 0.2
    expected = (0.1**2 / (0.01 + 0.01)) / 12  # one value off by 0.1 at ref 0.1
    assert relmse(image, reference) == pytest.approx(expected)
    assert relmse(reference, reference) == 0.0
    np.testing.assert_allclose(channel_means(image), [0.125, 0.1, 0.1])
    assert difference(image, reference)[0, 0, 0] == pytest.approx(0.1)
    result = compare(image, reference)
    assert result.max_abs_difference == pytest.approx(0.1)
    assert result.summary().startswith(f"relmse={expected:.6g} mean_a=0.125,0.1,0.1")
    with pytest.raises(ValueError, match="shapes"):
        relmse(image, np.zeros((2, 3, 3)))
    image[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match="image has 1 NaN"):
        relmse(image, reference)
