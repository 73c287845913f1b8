"""The render API: spp and time budgets, Ctrl-C, the technique registry, argument errors."""

import time

import numpy as np
import pytest

from renderer import render as render_module
from renderer.film import Film
from renderer.render import available_techniques, pass_size, register_technique, render, technique_class
from tests.renderer.handmade import cornell_box


def test_result_carries_image_variance_and_counts():
    result = render(cornell_box(20, 10), spp=5, seed=3, progress=False)
    assert result.image.shape == (10, 20, 3) and result.variance.shape == (10, 20, 3)
    assert result.spp == 5 and not result.interrupted and result.technique == "path" and result.seed == 3
    assert result.seconds > 0 and result.compile_seconds >= 0 and result.rays >= 5 * 200
    assert result.samples_per_second > 0 and result.rays_per_second > 0
    np.testing.assert_allclose(result.stderr, np.sqrt(result.variance))
    assert np.array_equal(result.image, result.film.mean())


def test_time_budget_ends_the_render():
    result = render(cornell_box(32, 32), seconds=0.5, progress=False)
    assert result.spp >= 1 and not result.interrupted
    assert result.seconds < 5.0
    capped = render(cornell_box(32, 32), spp=10**7, seconds=0.3, progress=False)
    assert capped.interrupted and 1 <= capped.spp < 10**7


def test_passes_are_cut_to_whole_packets_within_the_budget():
    assert [pass_size(wanted, None, 4) for wanted in (1, 3, 4, 5, 7, 8, 9)] == [4, 4, 4, 4, 4, 8, 8]
    assert pass_size(9, 6, 4) == 4 and pass_size(9, 3, 4) == 3 and pass_size(2, 2, 4) == 2
    assert [pass_size(wanted, limit, 1) for wanted, limit in ((5, None), (5, 3), (1, 1))] == [5, 3, 1]
    # an spp budget that is no multiple of the packet still ends exactly on it
    result = render(cornell_box(8, 8), spp=7, progress=False)
    assert result.spp == 7


class _Interrupting:
    """A technique that adds constant samples and raises KeyboardInterrupt in its third pass."""

    def __init__(self, scene, kernel_scene, **options):
        self.camera = kernel_scene.camera
        self.passes = 0

    def compile(self):
        pass

    def render_pass(self, film: Film, seed, sample_start, n_samples):
        self.passes += 1
        if self.passes == 3:
            raise KeyboardInterrupt
        film.total += n_samples
        film.total_sq += n_samples
        film.count += n_samples
        return 0


def test_ctrl_c_keeps_the_image_so_far_and_plugins_register():
    register_technique("interrupting-test")(_Interrupting)
    assert technique_class("interrupting-test") is _Interrupting
    result = render(cornell_box(8, 8), technique="interrupting-test", spp=1000, progress=False)
    assert result.interrupted
    assert 1 <= result.spp < 1000
    np.testing.assert_allclose(result.image, 1.0)


class _SlowToCompile(_Interrupting):
    def compile(self):
        time.sleep(0.3)


def test_a_long_warm_up_says_it_is_compiling(monkeypatch, capsys):
    register_technique("slow-compile-test")(_SlowToCompile)
    monkeypatch.setattr(render_module, "COMPILE_NOTICE_SECONDS", 0.05)
    render(cornell_box(8, 8), technique="slow-compile-test", spp=1, progress=True)
    assert "compiling the slow-compile-test kernels" in capsys.readouterr().err
    render(cornell_box(8, 8), technique="slow-compile-test", spp=1, progress=False)  # quiet: no notice
    monkeypatch.setattr(render_module, "COMPILE_NOTICE_SECONDS", 5.0)
    render(cornell_box(8, 8), technique="slow-compile-test", spp=1, progress=True)  # short: no notice
    assert "compiling" not in capsys.readouterr().err


def test_registry_finds_techniques_by_module_name():
    assert "path" in available_techniques()
    assert technique_class("path").__name__ == "PathTechnique"
    with pytest.raises(ValueError, match="unknown technique 'nope'"):
        render(cornell_box(8, 8), technique="nope", spp=1)
    with pytest.raises(ValueError, match="unknown options"):
        render(cornell_box(8, 8), spp=1, progress=False, colour="blue")


@pytest.mark.parametrize("kwargs,match", [({"spp": 0}, "spp"), ({"spp": 1.5}, "spp"), ({"seconds": -1}, "seconds"),
                                          ({"seed": -3}, "seed")])
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        render(cornell_box(8, 8), progress=False, **kwargs)
