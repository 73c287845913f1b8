"""The command line: info, compare, render (budgets, outputs, Ctrl-C) and its errors."""

from __future__ import annotations

import numpy as np
import pytest

from renderer import render as render_module
from renderer.cli import main
from renderer.imageio import read_image, write_image
from renderer.scene.builtin import reference

TINY = """<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 0, 3" target="0, 0, 0" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="6"/><rfilter type="box"/></film>
    </sensor>
    <shape type="rectangle" id="floor">
        <transform name="to_world"><scale value="3"/></transform>
        <bsdf type="diffuse"/>
    </shape>
    <shape type="rectangle" id="lamp">
        <transform name="to_world"><scale value="0.3"/><rotate x="1" angle="180"/><translate z="1"/></transform>
        <bsdf type="diffuse"/>
        <emitter type="area"><rgb name="radiance" value="20, 20, 20"/></emitter>
    </shape>
</scene>
"""


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.xml"
    path.write_text(TINY)
    return path


def test_info_lists_counts_materials_and_emitters(capsys):
    assert main(["info", "cornell-glossy"]) == 0
    out = capsys.readouterr().out
    assert "8 shapes, 36 triangles, 72 vertices" in out
    assert "blendbsdf weight 0.6" in out and "roughconductor (0.8, 0.8, 0.8) alpha 0.08" in out
    assert "bounds     (-1, -1.01, -1) .. (1, 1, 1)" in out
    assert "emitters   1" in out and "radiance (73.55, 55.95, 27.01), area 0.0437 m^2" in out


def test_info_reports_scene_errors_with_file_and_line(tmp_path, capsys):
    bad = tmp_path / "bad.xml"
    bad.write_text('<scene version="3.0.0">\n<shape type="sphere"/>\n</scene>\n')
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"renderer: error: {bad}:2: <shape type='sphere'>: unsupported shape type")


def test_compare_prints_relmse_and_writes_difference(tmp_path, capsys):
    ref = reference("cornell-box").astype(np.float64)
    image = ref * 1.1
    write_image(tmp_path / "a.exr", image)
    assert main(["compare", str(tmp_path / "a.exr"), "cornell-box", "-o", str(tmp_path / "diff.npy")]) == 0
    out = capsys.readouterr().out
    expected = np.mean((image.astype(np.float32) - ref) ** 2 / (ref**2 + 0.01))
    last = out.strip().splitlines()[-1]
    assert last.startswith(f"relmse={expected:.6g} ")
    assert "A / B      (1.1, 1.1, 1.1)" in out
    np.testing.assert_allclose(read_image(tmp_path / "diff.npy"), image.astype(np.float32) - ref, atol=1e-6)
    assert main(["compare", str(tmp_path / "a.exr"), str(tmp_path / "missing.exr")]) == 2
    assert "no such image file" in capsys.readouterr().err


def test_render_tiny_scene_to_each_format(tiny, tmp_path, capsys):
    for suffix in (".npy", ".exr", ".png"):
        output = tmp_path / f"out{suffix}"
        assert main(["render", str(tiny), "--spp", "2", "--seed", "3", "-q", "-o", str(output)]) == 0
        image = read_image(output)
        assert image.shape == (6, 8, 3) and np.all(np.isfinite(image))
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("spp=2 seconds=") and "interrupted=0" in last
    # The floor, lit from above, is seen in every pixel: the image is not black.
    assert read_image(tmp_path / "out.npy").mean() > 0.05


def test_render_with_time_budget_and_variance(tiny, tmp_path, capsys):
    output, variance = tmp_path / "t.npy", tmp_path / "v.npy"
    assert main(["render", str(tiny), "--time", "0.3", "-q", "-o", str(output), "--variance", str(variance)]) == 0
    assert read_image(output).shape == read_image(variance).shape == (6, 8, 3)
    assert np.all(read_image(variance) >= 0)


def test_render_default_output_name(tiny, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["render", str(tiny), "--spp", "1", "-q"]) == 0
    assert (tmp_path / "tiny.exr").is_file()


def test_ctrl_c_writes_the_image_so_far(tiny, tmp_path, monkeypatch, capsys):
    base = render_module.technique_class("path")

    class Interrupted(base):
        passes = 0

        def render_pass(self, film, seed, sample_start, n_samples):
            Interrupted.passes += n_samples > 0  # compile() runs a pass of 0 samples
            if Interrupted.passes > 1:
                raise KeyboardInterrupt
            return super().render_pass(film, seed, sample_start, n_samples)

    monkeypatch.setitem(render_module._TECHNIQUES, "interrupted-path", Interrupted)
    output = tmp_path / "partial.npy"
    assert main(["render", str(tiny), "--technique", "interrupted-path", "--spp", "1000", "-q", "-o", str(output)]) == 0
    out = capsys.readouterr().out
    assert "interrupted, image so far" in out and "interrupted=1" in out
    assert np.all(np.isfinite(read_image(output)))


def test_render_errors_come_before_any_work(tiny, tmp_path, capsys):
    assert main(["render", str(tiny), "--technique", "nope", "-q"]) == 2
    assert "unknown technique 'nope'" in capsys.readouterr().err
    assert main(["render", str(tiny), "-o", str(tmp_path / "x.jpg"), "-q"]) == 2
    assert "unknown image format '.jpg'" in capsys.readouterr().err
    assert main(["render", str(tiny), "-o", str(tmp_path / "no" / "x.exr"), "-q"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["render", str(tiny), "--spp", "0", "-q", "-o", str(tmp_path / "x.exr")]) == 2
    assert "spp must be a positive integer" in capsys.readouterr().err
    assert not list(tmp_path.glob("x*"))
    with pytest.raises(SystemExit):
        main(["render", "--spp", "4", "--time", "1"])


def test_list_techniques(capsys):
    assert main(["render", "--list-techniques"]) == 0
    assert "path" in capsys.readouterr().out.split()
