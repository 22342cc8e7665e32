"""Tests for rise_formation_env.report.rendering (Agg only, no display needed)."""

from __future__ import annotations

import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from rise_formation_env.report.rendering import (  # noqa: E402
    FormationRenderer,
    RenderSnapshot,
    plot_trajectories,
)

NAMES = ("L", "F1", "F2", "F3", "F4", "F5")
PARENT = (-1, 0, 0, 1, 2, 2)


def _wedge_front() -> np.ndarray:
    return np.array([[0, 0], [-1.5, 1.7], [-1.5, -1.7], [-3, 3.4], [-3, -3.4], [-3, 0]], float)


def _snap(front=None, heading=None, names=NAMES, parent=PARENT, collided=None,
          circles=None, circle_radius=None, walls=None, trails=None, reference=None,
          reference_trail=None, t=1.5) -> RenderSnapshot:
    front = _wedge_front() if front is None else np.asarray(front, float).reshape(-1, 2)
    n = len(front)
    heading = np.zeros(n) if heading is None else np.asarray(heading, float)
    body = front - 0.2 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    return RenderSnapshot(
        t=t,
        names=tuple(names),
        front=front,
        heading=heading,
        body_center=body,
        body_radius=0.35,
        parent=tuple(parent),
        circles=np.zeros((0, 2)) if circles is None else np.asarray(circles, float),
        circle_radius=np.zeros(0) if circle_radius is None else np.asarray(circle_radius, float),
        walls=np.zeros((0, 4)) if walls is None else np.asarray(walls, float),
        reference=reference,
        trails=np.zeros((n, 0, 2)) if trails is None else np.asarray(trails, float),
        collided=np.zeros(n, bool) if collided is None else np.asarray(collided, bool),
        reference_trail=reference_trail,
    )


def _empty_snap(t=1.5) -> RenderSnapshot:
    return _snap(front=np.zeros((0, 2)), heading=np.zeros(0), names=(), parent=(), t=t)


def _red_mask(frame: np.ndarray) -> np.ndarray:
    f = frame.astype(int)
    return (f[..., 0] > 200) & (f[..., 1] < 80) & (f[..., 2] < 80)


def _non_white(frame: np.ndarray) -> np.ndarray:
    return np.any(frame < 200, axis=-1)


@pytest.fixture
def renderer():
    r = FormationRenderer("rgb_array", width=320, height=240, view_radius=6.0, follow=False)
    yield r
    r.close()


@pytest.mark.parametrize("size", [(640, 480), (333, 211), (101, 99)])
def test_rgb_array_shape_and_dtype(size):
    w, h = size
    r = FormationRenderer("rgb_array", width=w, height=h)
    frame = r.render(_snap())
    r.close()
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8
    assert frame.shape == (h, w, 3)


def test_robot_changes_pixels_at_projected_centre(renderer):
    empty = renderer.render(_empty_snap())
    one = _snap(front=[[2.0, 1.0]], heading=[0.0], names=("L",), parent=(-1,))
    frame = renderer.render(one)
    assert frame.shape == empty.shape
    assert np.any(frame != empty)
    row, col = np.round(renderer.world_to_pixel(one.body_center[0])).astype(int)
    assert 0 <= row < frame.shape[0] and 0 <= col < frame.shape[1]
    win = (slice(max(row - 3, 0), row + 4), slice(max(col - 3, 0), col + 4))
    assert _non_white(frame[win]).mean() > 0.9  # the filled disc covers the centre
    assert np.any(frame[win] != empty[win])


def test_follow_centres_on_mean_of_robots():
    r = FormationRenderer("rgb_array", width=200, height=100, view_radius=5.0, follow=True)
    snap = _snap(front=_wedge_front() + np.array([100.0, -40.0]))
    r.render(snap)
    x0, x1 = r._ax.get_xlim()
    y0, y1 = r._ax.get_ylim()
    c = snap.body_center.mean(axis=0)
    assert np.allclose([(x0 + x1) / 2, (y0 + y1) / 2], c)
    assert np.isclose(x1 - x0, 10.0) and np.isclose(y1 - y0, 5.0)  # equal aspect
    r.close()


def test_collided_robot_is_red(renderer):
    ok = renderer.render(_snap())
    assert not np.any(_red_mask(ok))
    collided = np.zeros(6, bool)
    collided[4] = True
    frame = renderer.render(_snap(collided=collided))
    red = _red_mask(frame)
    assert red.sum() > 20
    row, col = np.round(renderer.world_to_pixel(_snap().body_center[4])).astype(int)
    assert red[row - 2:row + 3, col - 2:col + 3].any()


def test_zero_obstacles_zero_trails_and_full_scene(renderer):
    frame = renderer.render(_snap())  # (0, 2) circles, (0, 4) walls, T = 0 trails
    assert frame.shape == (240, 320, 3)
    front = _wedge_front()
    trails = front[:, None, :] + np.linspace(-3, 0, 25)[None, :, None] * np.array([1.0, 0.0])
    full = _snap(
        circles=[[4.0, 2.0], [5.0, -3.0]], circle_radius=[1.0, 0.7],
        walls=[[-8, 8, 6, 6.5], [-np.inf, -9, -np.inf, np.inf]], trails=trails,
        reference=np.array([0.6, 0.0, 0.3]),
        reference_trail=np.c_[np.linspace(-3, 0.6, 20), np.zeros(20)],
    )
    frame2 = renderer.render(full)
    assert frame2.shape == frame.shape and np.any(frame2 != frame)
    # Obstacle drawn grey at its centre.
    row, col = np.round(renderer.world_to_pixel([4.0, 2.0])).astype(int)
    px = frame2[row, col].astype(int)
    assert abs(px[0] - px[1]) < 10 and abs(px[1] - px[2]) < 10 and 60 < px[0] < 200


def test_non_finite_state_does_not_crash():
    r = FormationRenderer("rgb_array", width=160, height=120, follow=True)
    front = _wedge_front()
    front[1] = np.nan
    frame = r.render(_snap(front=front))
    assert frame.shape == (120, 160, 3)
    r.close()


def test_human_mode_returns_none_and_close_is_idempotent():
    r = FormationRenderer("human", width=160, height=120)
    assert r.render(_snap()) is None
    r.close()
    r.close()


def test_render_after_close_recreates_figure(renderer):
    renderer.render(_snap())
    renderer.close()
    assert renderer.render(_snap()).shape == (240, 320, 3)


@pytest.mark.parametrize("mode", ["ansi", "rgb", None])
def test_invalid_render_mode_raises(mode):
    with pytest.raises(ValueError, match="render_mode") as exc:
        FormationRenderer(mode)
    assert "rgb_array" in str(exc.value) and "human" in str(exc.value)


def test_plot_trajectories_one_line_per_robot():
    fig = Figure(figsize=(4, 3))
    ax = fig.add_subplot()
    front = _wedge_front()
    t = np.linspace(0.0, 10.0, 50)
    trajs = {n: front[i] + np.c_[t, 0.2 * np.sin(t)] for i, n in enumerate(NAMES)}
    parents = {n: (NAMES[p] if p >= 0 else None) for n, p in zip(NAMES, PARENT)}
    moving = np.stack([np.array([[4.0, 2.0], [5.0, -3.0]]) + 0.1 * k for k in range(10)])
    plot_trajectories(ax, trajs, parents, circles=moving, circle_radius=[1.0, 0.7],
                      walls=np.array([[-8, 8, 6, 6.5]]), title="Fig. 7")
    assert len(ax.lines) == len(NAMES)
    assert [ln.get_label() for ln in ax.lines] == list(NAMES)
    assert ax.get_legend() is not None
    assert ax.get_title() == "Fig. 7"
    FigureCanvasAgg(fig).draw()

    ax2 = Figure().add_subplot()
    plot_trajectories(ax2, trajs, circles=np.array([[4.0, 2.0]]), circle_radius=0.5)
    plot_trajectories(ax2.figure.add_subplot(2, 1, 2), trajs, circles=np.zeros((0, 2)))
    assert len(ax2.lines) == len(NAMES)


def test_missing_matplotlib_message(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # makes `import matplotlib` fail
    with pytest.raises(ImportError, match="pip install matplotlib"):
        FormationRenderer("rgb_array")


def test_module_import_does_not_import_matplotlib():
    code = (
        "import sys, rise_formation_env.report.rendering as r; "
        "assert r.FormationRenderer and 'matplotlib' not in sys.modules, "
        "sorted(m for m in sys.modules if m.startswith('matplotlib'))"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
