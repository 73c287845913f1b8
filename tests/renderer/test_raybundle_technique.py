"""Ray bundles through the render loop (``render(..., technique="raybundle")``)."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.render import render
from tests.renderer.raybundle_scenes import enclosure


def test_render_loop_technique():
    result = render(enclosure(), technique="raybundle", spp=4, progress=False, patches=300, lines=32, eye_spp=1)
    assert result.image.shape == (24, 24, 3)
    assert result.spp == 4
    assert np.isfinite(result.image).all()
    with pytest.raises(ValueError, match="unknown options"):
        render(enclosure(), technique="raybundle", spp=1, progress=False, bogus=1)


def test_cli_technique_options_are_parsed():
    from renderer.cli import technique_options

    assert technique_options(["patches=300", "max_edge=0.25", "name=fast"]) == {"patches": 300, "max_edge": 0.25,
                                                                                "name": "fast"}
    with pytest.raises(ValueError, match="--option"):
        technique_options(["patches"])
