"""Figures and animations render from known tracks and are written atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.transforms import Bbox
from PIL import Image

from analysis.evaluate import FlownTrack
from analysis.plots import Mark, Track, animate_tracks, drone_colours, flight_figure, save_figure, swarm_figure
from core.model import Box, Scene

SCENE = Scene(Box(np.zeros(3), np.array([2.0, 2.0, 2.0])), (Box(np.array([0.5, 0.5, 0.9]), np.array([1.5, 1.5, 1.0])),))


def _tracks(flown: bool) -> list[Track]:
    out = []
    t = np.linspace(0, 4, 81)
    for k in range(3):
        path = np.array([[0.4, 0.4 + 0.5 * k, 0.5], [1.6, 0.4 + 0.5 * k, 0.5], [1.6, 0.4 + 0.5 * k, 1.5]])
        planned = np.stack([np.interp(t, [0, 2, 4], path[:, a]) for a in range(3)], axis=1)
        f = FlownTrack(str(k), t, planned + 0.03) if flown else None
        out.append(Track(str(k), path, t, planned, f, np.full(len(t), np.sqrt(3) * 0.03) if flown else None))
    return out


def test_run_and_bundle_figures_are_written(tmp_path: Path) -> None:
    for flown in (True, False):
        fig = flight_figure(SCENE, _tracks(flown), "test")
        out = save_figure(fig, tmp_path / f"f{flown}.png")
        with Image.open(out) as im:
            assert im.size == (1600, 850)
            # Not blank: the obstacle box colour and drone colours are drawn.
            assert len(im.convert("RGB").getcolors(maxcolors=1 << 20) or ()) > 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fFalse.png", "fTrue.png"]  # no temp files left


def test_figure_without_scene_uses_data_bounds(tmp_path: Path) -> None:
    out = save_figure(flight_figure(None, _tracks(True), "no scene"), tmp_path / "n.png")
    assert out.stat().st_size > 10_000


def test_animation_has_the_requested_frames(tmp_path: Path) -> None:
    out = animate_tracks(SCENE, _tracks(True), tmp_path / "a.gif", "swarm", fps=5, max_frames=6)
    with Image.open(out) as im:
        assert im.n_frames == 6


def test_colours_are_distinct_for_twenty_drones() -> None:
    assert len(set(drone_colours(20))) == 20


def _boxes_overlap(a: Bbox, b: Bbox) -> bool:
    return bool(a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1)


def test_top_view_legend_stays_off_the_plot() -> None:
    """The close-approach legend sits outside the top view, where it hides no start or goal row."""
    marks = [Mark("closest pair (estimate): 0 and 1, 0.45 m at 3.2 s (separation 1.13)",
                  np.array([[1.6, 0.4, 0.5], [1.6, 0.9, 0.5]]), "red")]
    fig = flight_figure(SCENE, _tracks(True), "t", marks)
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    top = next(ax for ax in fig.axes if ax.get_title() == "top view")
    legend = top.get_legend()
    assert legend is not None
    assert not _boxes_overlap(legend.get_window_extent(renderer), top.get_window_extent(renderer))


def test_animation_z_label_clears_the_top_views_y_label() -> None:
    """The hall's wide 3D view puts its z label at the axes' right edge: it must not run into "y (m)"."""
    hall = Scene(Box(np.zeros(3), np.array([10.0, 10.0, 3.0])))
    fig, ax3, top = swarm_figure(hall, _tracks(False))
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    z = ax3.zaxis.label.get_window_extent(renderer)
    assert not _boxes_overlap(z, top.yaxis.label.get_window_extent(renderer))
    assert z.x1 < top.get_tightbbox(renderer).x0


def test_titles_name_a_folder_called_run_by_its_parent(tmp_path: Path) -> None:
    from analysis.show import folder_label

    assert folder_label("run", tmp_path / "thesis" / "run") == "thesis/run"
    assert folder_label("bundle", tmp_path / "thesis" / "bundle-smooth") == "thesis/bundle-smooth"
    assert folder_label("run", tmp_path / "api" / "fast") == "run fast"
