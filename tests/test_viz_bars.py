"""plot_bars's label rotation and negative values (added for the course's bar charts)."""
import io

from pandas_nb.viz.static import plot_bars


def _image(png):
    from matplotlib.image import imread

    return imread(io.BytesIO(png))


def test_plot_bars_rotated_labels_negative_values_and_outside_legend():
    many = {f"joint_{i}_flex": v for i, v in enumerate([-0.4, 0.2, 0.9, 1.0, -0.1])}
    assert _image(plot_bars(many, label_rotation=60, size=(6.0, 3.0))).shape[:2] == (300, 600)
    grouped = {"hand": {"a": 1.0, "b": 2.0}, "face": {"a": 1.5, "b": 0.5}}
    assert _image(plot_bars(grouped, legend="outside", label_rotation=45)).shape[:2] == (320, 500)
