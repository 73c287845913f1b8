"""figure3 panel, report page and plots, the combined CLI options: outputs without long renders."""

import argparse

import numpy as np
import pytest
from PIL import Image

from renderer.cli import main
from renderer.figure3 import TILES, write_panel
from renderer.report import _check, difference_image, page, plot_convergence


def fake_images(h=12, w=16):
    rng = np.random.default_rng(0)
    images = {key: rng.random((h, w, 3)) for key, _ in TILES if not key.startswith("weight") and key != "reference"}
    images["weight_bdpt"] = rng.random((h, w))
    images["weight_raybundle"] = 1.0 - images["weight_bdpt"]
    return images


def test_the_panel_is_a_png_with_every_tile(tmp_path):
    images = fake_images()
    out = write_panel(tmp_path / "panel.png", images, images["combined"] * 0.9, "title")
    with Image.open(out) as png:
        assert png.format == "PNG" and png.size[0] > 4 * 100
    assert [p.name for p in tmp_path.iterdir()] == ["panel.png"]  # no temporary file left


def test_difference_image_is_a_colour_map_of_the_relative_error():
    ref = np.full((4, 4, 3), 2.0)
    same = difference_image(ref, ref)
    far = difference_image(ref + 4.0, ref)
    assert same.shape == (4, 4, 3) and np.all((same >= 0) & (same <= 1))
    assert np.all(far.mean(axis=2) > same.mean(axis=2))


def test_the_page_lists_every_technique_and_the_plot_is_written(tmp_path):
    rows = [{"scene": "cornell-box", "technique": t, "relmse": 0.1 * (i + 1), "seconds": 8.0, "samples": 3,
             "budget": 8.0} for i, t in enumerate(("path", "combined-prefix"))]
    text = page(rows, ["cornell-box"], ["path", "combined-prefix"], 8.0)
    assert text.count("<tr><td>") == 2 and "cornell-box-combined-prefix-difference.png" in text
    plot_convergence(tmp_path / "c.png", "cornell-box", {"path": [(1.0, 0.5), (2.0, 0.25)]})
    with Image.open(tmp_path / "c.png") as png:
        assert png.format == "PNG"


@pytest.mark.parametrize("field, value, message", [
    ("scenes", "attic", "unknown scene"), ("techniques", "photon", "unknown technique"),
    ("seconds", -1.0, "--seconds"), ("fractions", "0.5,2", "--fractions"),
])
def test_report_arguments_are_checked(field, value, message):
    args = argparse.Namespace(scenes="cornell-box", techniques="path", seconds=8.0, fractions="0.5")
    setattr(args, field, value)
    with pytest.raises(ValueError, match=message):
        _check(args)


def test_weights_belong_to_the_combined_technique(capsys):
    assert main(["render", "cornell-box", "--technique", "path", "--weights", "seed", "--spp", "1", "-q",
                 "-o", "x.npy"]) == 2
    assert "only --technique combined" in capsys.readouterr().err
