"""Pictures: frame shape and content, region colours where the regions project, files, rollouts."""

from __future__ import annotations

import dataclasses

import imageio.v3 as iio
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import proj3d
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from uavpath import baselines
from uavpath.world import env, render


@pytest.fixture(scope="module")
def world():
    # E5 throughout (and in test_cli.py): each scenario costs a compile of reset and step.
    params = env.make_params("E5")
    _, state = render._reset(jax.random.PRNGKey(0), params)
    return params, state


def _drawn(params, state, size=(480, 360), **kwargs):
    """``draw`` on a fresh Agg figure: ``(ax, image (H, W, 3))``."""
    fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1), projection="3d")
    render.draw(ax, params, state, **kwargs)
    canvas.draw()
    return ax, np.asarray(canvas.buffer_rgba())[..., :3].astype(int)


def _pixel_box(ax, lo, hi, height):
    """Pixel rows and columns spanned by the projection of the box ``[lo, hi]``."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    xs, ys, _ = proj3d.proj_transform(*corners.T, ax.get_proj())
    px = ax.transData.transform(np.column_stack([xs, ys]))
    cols = slice(int(px[:, 0].min()), int(px[:, 0].max()) + 1)
    rows = slice(int(height - px[:, 1].max()), int(height - px[:, 1].min()) + 1)
    return rows, cols


def _blue(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (b - r > 25) & (b > g + 10)


def _green(img):
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (g - r > 25) & (g > b + 10)


def test_render_frame_has_requested_shape_and_content(world):
    params, state = world
    frame = render.render_frame(params, state, size=(320, 240))
    assert frame.shape == (240, 320, 3)
    assert frame.dtype == np.uint8
    assert frame.reshape(-1, 3).std(axis=0).max() > 20  # not a blank canvas


def test_start_is_blue_and_goal_green_where_they_project(world):
    params, state = world
    p = jax.device_get(params)
    ax, img = _drawn(params, state, lidar=False)
    start = img[_pixel_box(ax, p.start_lo, p.start_hi, img.shape[0])]
    goal = img[_pixel_box(ax, p.goal_lo, p.goal_hi, img.shape[0])]
    assert _blue(start).mean() > 0.3
    assert _green(goal).mean() > 0.3
    assert _blue(goal).mean() < 0.05 and _green(start).mean() < 0.05


def test_moving_obstacles_change_colour(world):
    params, state = world  # half of the obstacles move
    orange = lambda img: ((img[..., 0] - img[..., 2] > 80) & (img[..., 1] > 90)).mean()  # noqa: E731
    _, moving = _drawn(params, state, lidar=False)
    still = dataclasses.replace(state, obstacle_vel=jnp.zeros_like(state.obstacle_vel))
    _, static = _drawn(params, still, lidar=False)
    assert orange(moving) > 0.01
    assert orange(static) < orange(moving) / 10


def test_parked_obstacles_are_not_drawn(world):
    params, state = world
    n_faces = lambda ax: sum(  # noqa: E731
        len(c.get_paths()) for c in ax.collections
        if isinstance(c, Poly3DCollection) and c.get_zorder() == 3
    )
    ax_all, _ = _drawn(params, state, size=(160, 120))
    parked = dataclasses.replace(state, obstacle_xy=state.obstacle_xy.at[0].set(-1.0e4))
    ax_parked, _ = _drawn(params, parked, size=(160, 120))
    cylinder_faces = 2 * render._SEGMENTS + 1
    assert n_faces(ax_all) - n_faces(ax_parked) == cylinder_faces


def test_lidar_rays_hit_red_and_can_be_hidden(world):
    params, state = world
    # Next to a cylinder, facing it: the forward ray hits.
    cx, cy = state.obstacle_xy[0]
    near = dataclasses.replace(
        state, pos=jnp.array([cx - 30.0, cy, 40.0]), yaw=jnp.asarray(0.0, jnp.float32)
    )
    red = lambda img: ((img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80)).sum()  # noqa: E731
    _, with_rays = _drawn(params, near)
    _, without = _drawn(params, near, lidar=False)
    assert red(with_rays) > red(without) + 20


def test_save_picture_and_gif_write_whole_files(world, tmp_path):
    params, state = world
    png = tmp_path / "sub" / "w.png"
    render.save_picture(png, params, state, size=(200, 150))
    assert iio.imread(png).shape[:2] == (150, 200)
    frames = [np.full((40, 60, 3), v, np.uint8) for v in (0, 120, 250)]
    gif = tmp_path / "e.gif"
    render.save_gif(gif, frames, fps=5)
    assert iio.imread(gif, index=None).shape[:3] == (3, 40, 60)
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["e.gif", "sub", "w.png"]  # no temps


def test_rollout_is_reproducible_and_stops_at_max_steps():
    params = env.make_params("E0")
    a = render.rollout(params, jax.random.PRNGKey(3), render.make_policy("random", params), 4)
    b = render.rollout(params, jax.random.PRNGKey(3), render.make_policy("random", params), 4)
    assert len(a.states) == 5 and len(a.infos) == 4 and a.trail.shape == (5, 3)
    np.testing.assert_array_equal(a.trail, b.trail)
    assert np.ptp(a.trail, axis=0).max() > 1.0  # it moved
    assert render.outcome(a) == "running"
    hover = render.rollout(params, jax.random.PRNGKey(3), render.make_policy("hover", params), 3)
    np.testing.assert_allclose(hover.trail, hover.trail[:1].repeat(4, axis=0))


def test_goal_policy_reaches_the_goal_in_an_empty_world():
    params = env.make_params("E0")
    episode = render.rollout(params, jax.random.PRNGKey(1), render.jitted(baselines.make("goal", params)),
                             120)
    assert render.outcome(episode) == "success"
    assert len(episode.infos) < 100
    assert render.episode_return(episode) == pytest.approx(sum(i["reward"] for i in episode.infos))


def test_unknown_policy_is_refused(world):
    with pytest.raises(ValueError, match="unknown policy 'fly'"):
        render.make_policy("fly", world[0])
