"""pandas_nb.viz.diagrams: the part legend's colours are the pictures' colours; the architecture
diagram draws for any architecture."""
import io

import numpy as np
import pytest

import data_synth
from pandas_nb.config import PaNDaSConfig
from pandas_nb.viz.colors import resolve_colors
from pandas_nb.viz.diagrams import part_colors, part_legend, plot_architecture


def _image(png):
    from matplotlib.image import imread

    return imread(io.BytesIO(png))


def test_part_colors_match_the_mesh_pictures():
    hand = data_synth.make_template("hand")
    colors = part_colors(hand.labels, hand.part_names)
    drawn = resolve_colors(hand.labels, len(hand.V), len(hand.F), cmap="tab20").rgb
    assert list(colors) == [hand.part_names[k] for k in np.unique(hand.labels)]
    for k, name in enumerate(hand.part_names):
        np.testing.assert_allclose(drawn[hand.labels == k], np.tile(colors[name], ((hand.labels == k).sum(), 1)), atol=1e-6)
    image = _image(part_legend(hand.labels, hand.part_names))
    assert image.shape[0] > 20 and image.shape[1] > 200


def test_part_colors_reject_bad_labels():
    with pytest.raises(ValueError, match="integer"):
        part_colors(np.array([0.5, 1.0]), ["a", "b"])
    with pytest.raises(ValueError, match="names"):
        part_colors(np.array([0, 3]), ["a", "b"])


@pytest.mark.parametrize("preset", ["tiny", "cpu-fast"])
def test_plot_architecture_draws(preset):
    image = _image(plot_architecture(771, 1538, PaNDaSConfig.preset(preset).arch))
    assert image.shape[:2] == (560, 1200)
