"""Pictures of the UAV world (Fig. 8 and 11 of the paper): matplotlib, on the numpy side only.

``draw`` paints one state on a 3-D Axes; ``render_frame`` returns it as an RGB array (Agg, no
pyplot state); ``save_picture`` and ``save_gif`` write files atomically; ``rollout`` runs one
episode with the jitted core and a simple policy, to have something to draw::

    params = uavpath.world.env.make_params("E5")
    episode = rollout(params, jax.random.PRNGKey(0), make_policy("goal", params), 100)
    save_picture("e5.png", params, episode.states[-1], trail=episode.trail)

Colours follow the paper: the start region is blue, the goal region and sphere green.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import imageio.v3 as iio
import jax
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from uavpath import files
from uavpath.world import env, lidar

Policy = Callable[[np.ndarray, np.random.Generator], np.ndarray]


class Recurrent(NamedTuple):
    """A :func:`rollout` policy with memory: ``start()`` is its state at an episode's first
    step, ``step(state, obs, rng) -> (state, action)`` one step of it."""

    start: Callable[[], Any]
    step: Callable[[Any, np.ndarray, np.random.Generator], tuple[Any, np.ndarray]]


START_COLOUR = "#1f5fd6"
GOAL_COLOUR = "#1e9e3a"
STATIC_COLOUR = "#8a96a8"
MOVING_COLOUR = "#f08c1e"
UAV_COLOUR = "#111111"
TRAIL_COLOUR = "#7b2fbe"
HIT_COLOUR = "#e8202a"
MISS_COLOUR = "#c4c4c4"

_PARKED_X = -1000.0  # obstacles left of this were never placed (env parks them at -1e4)
_SEGMENTS = 24  # polygon sides of a cylinder
_LIGHT = np.array([-0.4, -0.6, 0.7]) / np.linalg.norm([-0.4, -0.6, 0.7])
_ARROW_SECONDS = 2.0  # a moving obstacle's arrow shows where it will be this much later
_HEADING_LENGTH = 25.0  # metres


class Rollout(NamedTuple):
    """One episode: ``states[0]`` is the reset state, ``infos[t]`` belongs to step ``t + 1``.

    ``trail`` is the (len(states), 3) UAV position of every state; each info carries the
    step's ``reward`` besides :func:`uavpath.world.env.step`'s own entries.
    """

    states: list[env.EnvState]
    trail: np.ndarray
    infos: list[dict[str, Any]]


# ---------------------------------------------------------------------------------------
# Geometry as polygons
# ---------------------------------------------------------------------------------------
def _box_faces(lo: np.ndarray | jax.Array, hi: np.ndarray | jax.Array) -> list[np.ndarray]:
    """The six (4, 3) faces of the axis-aligned box ``[lo, hi]``."""
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    c = np.array(
        [[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]]
    )
    quads = [(0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    return [c[list(q)] for q in quads]


def _cylinder_faces(x: float, y: float, radius: float, height: float) -> list[np.ndarray]:
    """Side quads (split at mid-height, for better depth sorting) and the top cap."""
    a = np.linspace(0.0, 2 * np.pi, _SEGMENTS + 1)
    ring = np.stack([x + radius * np.cos(a), y + radius * np.sin(a)], axis=1)
    faces = []
    for z0, z1 in ((0.0, height / 2), (height / 2, height)):
        for i in range(_SEGMENTS):
            p, q = ring[i], ring[i + 1]
            faces.append(np.array([[*p, z0], [*q, z0], [*q, z1], [*p, z1]]))
    faces.append(np.column_stack([ring[:-1], np.full(_SEGMENTS, height)]))
    return faces


def _sphere_faces(centre: np.ndarray | jax.Array, radius: float, n: int = 12) -> list[np.ndarray]:
    """Latitude-longitude quads of a sphere."""
    th = np.linspace(0.0, np.pi, n + 1)
    ph = np.linspace(0.0, 2 * np.pi, 2 * n + 1)
    pts = centre + radius * np.stack(
        [np.sin(th)[:, None] * np.cos(ph), np.sin(th)[:, None] * np.sin(ph),
         np.cos(th)[:, None] * np.ones_like(ph)], axis=-1
    )
    return [
        np.array([pts[i, j], pts[i, j + 1], pts[i + 1, j + 1], pts[i + 1, j]])
        for i in range(n) for j in range(2 * n)
    ]


def _shade(faces: list[np.ndarray], rgb: np.ndarray) -> np.ndarray:
    """Lambert-shaded colours (F, 3): a face turned to the light is brighter."""
    normals = np.array([np.cross(f[1] - f[0], f[2] - f[0]) for f in faces])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
    # Faces are not consistently oriented, so light either side of a face the same.
    light = np.abs(normals @ _LIGHT)
    return np.clip(rgb[None] * (0.6 + 0.45 * light[:, None]), 0.0, 1.0)


def _rgba(colour: str, alpha: float = 1.0) -> np.ndarray:
    rgb = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)]) / 255.0
    return np.append(rgb, alpha)


# ---------------------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------------------
def _obstacles(params: env.EnvParams, state: env.EnvState):
    """Yield ``(kind, faces, top_centre, velocity_xy)`` for every placed obstacle."""
    nc = params.n_cylinders
    for i, (x, y) in enumerate(state.obstacle_xy):
        if x < _PARKED_X:
            continue
        vel = state.obstacle_vel[i]
        if i < nc:
            h = float(params.cyl_height[i])
            yield "cylinder", _cylinder_faces(x, y, float(params.cyl_radius[i]), h), (x, y, h), vel
        else:
            half = params.box_half[i - nc]
            base = state.box_base[i - nc]
            lo = np.array([x - half[0], y - half[1], base])
            hi = np.array([x + half[0], y + half[1], base + 2 * half[2]])
            yield "box", _box_faces(lo, hi), (x, y, hi[2]), vel


@jax.jit
def _lidar_rays(state: env.EnvState, params: env.EnvParams):
    return lidar.directions(state.yaw), lidar.cast(state, params)


def _draw_world(ax, params: env.EnvParams) -> None:
    """World box wireframe and a light flight-band floor (drawn under everything else)."""
    wx, wy, wz = params.world
    for edge in _box_faces(np.zeros(3), params.world):
        ax.plot(*np.vstack([edge, edge[:1]]).T, color="#9a9a9a", lw=0.6, zorder=1)
    z = float(params.band[0])
    floor = [np.array([[0, 0, z], [wx, 0, z], [wx, wy, z], [0, wy, z]])]
    ax.add_collection3d(
        Poly3DCollection(floor, facecolor=(0.55, 0.7, 0.9, 0.08), edgecolor=(0.4, 0.5, 0.7, 0.5),
                         linestyle="--", linewidth=0.6, zorder=2),
        autolim=False,
    )


def _draw_solids(ax, params: env.EnvParams, state: env.EnvState) -> tuple[list[np.ndarray], int]:
    """Regions, goal sphere and obstacles as one collection, so faces are depth-sorted together.

    Returns the (x, y, z, vx, vy) of every moving obstacle's top, for the velocity arrows, and
    the number of static obstacles drawn.
    """
    faces, colours, edges, moving = [], [], [], []
    n_static = 0

    def add(fs, rgba, shaded=True, edge=(0.2, 0.2, 0.2, 0.15)):
        """Append faces; ``edge=None`` outlines each face in its own colour (hides seams)."""
        faces.extend(fs)
        if shaded:
            rgb = _shade(fs, rgba[:3])
            fc = list(np.column_stack([rgb, np.full(len(fs), rgba[3])]))
        else:
            fc = [rgba] * len(fs)
        colours.extend(fc)
        edges.extend(fc if edge is None else [edge] * len(fs))

    add(_box_faces(params.start_lo, params.start_hi), _rgba(START_COLOUR, 0.22), shaded=False)
    add(_box_faces(params.goal_lo, params.goal_hi), _rgba(GOAL_COLOUR, 0.18), shaded=False)
    add(_sphere_faces(state.goal, float(params.goal_radius)), _rgba(GOAL_COLOUR, 0.55),
        edge=(0.0, 0.0, 0.0, 0.0))
    for kind, fs, top, vel in _obstacles(params, state):
        is_moving = bool(np.any(vel != 0))
        rgba = _rgba(MOVING_COLOUR if is_moving else STATIC_COLOUR)
        if kind == "cylinder":  # smooth sides, outlined cap
            add(fs[:-1], rgba, edge=None)
            add(fs[-1:], rgba)
        else:  # a box: outline its edges
            add(fs, rgba)
        if is_moving:
            moving.append(np.array([*top, *vel]))
        else:
            n_static += 1
    ax.add_collection3d(
        Poly3DCollection(faces, facecolors=colours, edgecolors=edges, linewidths=0.4, zorder=3),
        autolim=False,
    )
    return moving, n_static


def draw(
    ax,
    params: env.EnvParams,
    state: env.EnvState,
    trail: np.ndarray | None = None,
    lidar: bool = True,
    title: str | None = None,
) -> None:
    """Draw the world, regions, obstacles, UAV, its ``trail`` (T, 3) and LIDAR rays on ``ax``.

    ``ax`` is a 3-D Axes (``projection="3d"``). Moving obstacles are orange with an arrow
    showing ``_ARROW_SECONDS`` of their motion; LIDAR rays that hit something are red, misses
    light grey. Lines are drawn above the solids (``computed_zorder`` off), so the UAV, its
    trail and rays are never hidden.
    """
    params, state = jax.device_get((params, state))
    _set_limits(ax, params)
    _draw_world(ax, params)
    moving, n_static = _draw_solids(ax, params, state)
    if moving:
        m = np.array(moving)
        z = m[:, 2] + 4.0
        ax.quiver(m[:, 0], m[:, 1], z, m[:, 3] * _ARROW_SECONDS, m[:, 4] * _ARROW_SECONDS,
                  np.zeros(len(m)), color="#b35900", lw=1.4, arrow_length_ratio=0.35, zorder=4)
    if trail is not None and len(trail) > 1:
        t = np.asarray(trail)
        ax.plot(t[:, 0], t[:, 1], t[:, 2], color=TRAIL_COLOUR, lw=1.8, zorder=5)
    pos = state.pos
    if lidar:
        dirs, dist = jax.device_get(_lidar_rays(state, params))
        ends = pos + dirs * dist[:, None]
        hit = dist < params.lidar_range
        colours = [HIT_COLOUR if h else MISS_COLOUR for h in hit]
        segs = np.stack([np.broadcast_to(pos, ends.shape), ends], axis=1)
        ax.add_collection3d(Line3DCollection(segs, colors=colours, linewidths=0.9, zorder=6),
                          autolim=False)
    fwd = np.array([np.cos(state.yaw), np.sin(state.yaw), 0.0]) * _HEADING_LENGTH
    ax.quiver(*pos, *fwd, color=UAV_COLOUR, lw=1.6, arrow_length_ratio=0.3, zorder=7)
    ax.scatter(*pos, s=28, color=UAV_COLOUR, depthshade=False, zorder=8)
    # The projected world overhangs the Axes box at the corners; clipping would cut it there.
    for artist in (*ax.collections, *ax.lines):
        artist.set_clip_on(False)
    _add_legend(ax, n_static > 0, bool(moving), trail is not None and len(trail) > 1, lidar)
    if title:
        ax.set_title(title, fontsize=10, pad=0)


def _set_limits(ax, params: env.EnvParams) -> None:
    """Fix the axes to the world box (no autoscaling) and style ticks and panes."""
    wx, wy, wz = (float(v) for v in params.world)
    ax.computed_zorder = False
    ax.set_xlim(0, wx)
    ax.set_ylim(0, wy)
    ax.set_zlim(0, wz)
    ax.set_autoscale_on(False)
    ax.set_box_aspect((wx, wy, 1.4 * wz), zoom=1.12)  # height exaggerated a little
    ax.set_xlabel("x (m)", fontsize=8, labelpad=-2)
    ax.set_ylabel("y (m)", fontsize=8, labelpad=-2)
    ax.zaxis.set_rotate_label(False)  # keep "z (m)" upright
    ax.set_zlabel("z (m)", fontsize=8, labelpad=-4, rotation=90)
    ax.tick_params(labelsize=7, pad=0)
    ax.set_zticks([0, wz / 2, wz])
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))


def _add_legend(ax, static: bool, moving: bool, trail: bool, lidar: bool) -> None:
    """A legend of what is in the picture."""
    handles: list[Patch | Line2D] = [
        Patch(color=START_COLOUR, alpha=0.45, label="start"),
        Patch(color=GOAL_COLOUR, alpha=0.7, label="goal"),
    ]
    if static:
        handles.append(Patch(color=STATIC_COLOUR, label="obstacle"))
    if moving:
        handles.append(Patch(color=MOVING_COLOUR, label="moving obstacle"))
    handles.append(Line2D([], [], color=UAV_COLOUR, marker="o", ms=4, lw=1.2, label="UAV"))
    if trail:
        handles.append(Line2D([], [], color=TRAIL_COLOUR, lw=1.8, label="path"))
    if lidar:
        handles.append(Line2D([], [], color=HIT_COLOUR, lw=1, label="LIDAR hit"))
    ax.legend(handles=handles, loc="upper left", fontsize=7, frameon=False, borderaxespad=0.2)


def render_frame(
    params: env.EnvParams,
    state: env.EnvState,
    trail: np.ndarray | None = None,
    lidar: bool = True,
    size: tuple[int, int] = (640, 480),
    elev: float = 28.0,
    azim: float = -50.0,
    title: str | None = None,
) -> np.ndarray:
    """The picture of ``state`` as an (H, W, 3) uint8 array, ``size = (W, H)`` pixels.

    The default camera looks across the start–goal diagonal, start on the left.
    """
    dpi = 100
    fig = Figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    # Nudged left: the right-hand z labels otherwise touch the edge of small frames.
    ax = fig.add_axes((-0.025, 0.0, 1.0, 0.95 if title else 1.0), projection="3d")
    ax.view_init(elev=elev, azim=azim)  # type: ignore[attr-defined]  # why: a 3d projection's Axes3D; stub says Axes
    draw(ax, params, state, trail=trail, lidar=lidar, title=title)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def show_human(params: env.EnvParams, state: env.EnvState, trail: np.ndarray | None = None,
               figure=None, lidar: bool = True):
    """Draw ``state`` in an interactive matplotlib window (``render_mode="human"``).

    Reuses ``figure`` when given (one window per environment) and returns it.
    """
    import matplotlib.pyplot as plt

    if figure is None or not plt.fignum_exists(figure.number):
        figure = plt.figure(figsize=(8, 6))
    figure.clear()
    ax = figure.add_subplot(projection="3d")
    ax.view_init(elev=28.0, azim=-50.0)
    draw(ax, params, state, trail=trail, lidar=lidar)
    figure.canvas.draw_idle()
    plt.pause(0.001)
    return figure


# ---------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------
def _write(path: str | Path, write: Callable[[Any], None]) -> None:
    """Call ``write(file)`` on a buffer in memory, then write its bytes into place atomically
    (parents created). The encoder never holds the real file: on a full disk it cannot be left
    to write into a closed one when it is collected ("Exception ignored ... write to closed
    file"), and the error names the path."""
    path = Path(path)
    buffer = io.BytesIO()
    write(buffer)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with files.atomic_writer(path, binary=True) as f:
            f.write(buffer.getbuffer())
    except OSError as e:
        if e.filename or not e.errno:  # already names its path, or is uavpath's own NotARegularFile
            raise
        raise OSError(e.errno, e.strerror, str(path)) from None


def save_picture(
    path: str | Path,
    params: env.EnvParams,
    state: env.EnvState,
    trail: np.ndarray | None = None,
    **frame_kwargs: Any,
) -> None:
    """Write :func:`render_frame` of ``state`` as a PNG; keywords go to ``render_frame``."""
    frame = render_frame(params, state, trail=trail, **frame_kwargs)
    _write(path, lambda f: iio.imwrite(f, frame, extension=".png"))


def save_gif(path: str | Path, frames: Sequence[np.ndarray], fps: float = 10) -> None:
    """Write equally sized (H, W, 3) uint8 ``frames`` as a looping GIF at ``fps``."""
    if not frames:
        raise ValueError("a GIF needs at least one frame")
    stack = np.stack(frames)
    _write(path, lambda f: iio.imwrite(f, stack, extension=".gif", duration=1000 / fps, loop=0))


# ---------------------------------------------------------------------------------------
# Episodes
# ---------------------------------------------------------------------------------------
def _random_policy(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, env.ACTION_SIZE).astype(np.float32)


def _hover_policy(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.zeros(env.ACTION_SIZE, np.float32)


@jax.jit
def _act(policy, obs: jax.Array) -> jax.Array:
    return policy(obs)


@jax.jit
def _act_step(policy, state: jax.Array, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
    state, action = policy.step(state, obs[None])
    return state, action[0]


POLICIES = ("random", "hover")


def jitted(policy) -> Policy | Recurrent:
    """A :func:`rollout` policy ``(obs, rng) -> action`` calling the pytree policy
    ``obs -> action`` (a baseline of :mod:`uavpath.baselines`, a shipped actor, a learner's
    greedy policy) jitted; a :class:`Recurrent` one for a policy with memory (``recurrent``
    true: ``init_state(n)`` and ``step(state, obs) -> (state, action)``, batched)."""
    if getattr(policy, "recurrent", False):
        return Recurrent(lambda: policy.init_state(1),
                         lambda state, obs, rng: jax.device_get(_act_step(policy, state, obs)))
    return lambda obs, rng: np.asarray(_act(policy, obs))


def make_policy(name: str, params: env.EnvParams) -> Policy:
    """A policy ``(obs, rng) -> action`` by name: ``random`` (uniform actions) or ``hover``
    (zero actions); the baselines of :mod:`uavpath.baselines` fly through :func:`jitted`."""
    if name == "random":
        return _random_policy
    if name == "hover":
        return _hover_policy
    raise ValueError(f"unknown policy {name!r}: use one of {', '.join(POLICIES)}")


_reset = jax.jit(env.reset)
_step = jax.jit(env.step)


def rollout(params: env.EnvParams, key: jax.Array, policy: Policy | Recurrent, max_steps: int) -> Rollout:
    """Run one episode from ``reset(key)`` for at most ``max_steps`` steps (or until it ends).

    The policy's numpy generator is seeded from ``key``, so a rollout is reproducible; a
    :class:`Recurrent` policy starts from its ``start()`` state.
    """
    k_reset, k_step, k_rng = jax.random.split(key, 3)
    rng = np.random.default_rng(np.asarray(jax.random.key_data(k_rng)))
    obs, state = _reset(k_reset, params)
    states = [jax.device_get(state)]
    infos: list[dict[str, Any]] = []
    memory = policy.start() if isinstance(policy, Recurrent) else None
    for _ in range(max_steps):
        if memory is None:
            action = policy(np.asarray(obs), rng)  # type: ignore[operator]  # why: memory is None: not Recurrent
        else:
            memory, action = policy.step(memory, np.asarray(obs), rng)  # type: ignore[union-attr]  # why: as above
        obs, state, reward, terminated, truncated, info = _step(k_step, state, action, params)
        states.append(jax.device_get(state))
        infos.append(dict(jax.device_get(info), reward=float(reward)))
        if terminated or truncated:
            break
    return Rollout(states, np.array([s.pos for s in states]), infos)


def outcome(episode: Rollout) -> str:
    """``success``, ``collision``, ``out_of_bounds``, ``timeout``, or ``running`` if cut short."""
    if not episode.infos:
        return "running"
    last = episode.infos[-1]
    for name in ("success", "collision", "out_of_bounds", "timeout"):
        if last[name]:
            return name
    return "running"


def episode_return(episode: Rollout) -> float:
    """Sum of the rewards of every step."""
    return float(sum(info["reward"] for info in episode.infos))
