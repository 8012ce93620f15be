"""Matplotlib drawing for the formation environment (headless-safe).

The environment imports this module lazily, only when a render mode is requested, so matplotlib
is never a hard dependency of the simulator. ``rgb_array`` frames are drawn with a
``matplotlib.figure.Figure`` on a ``FigureCanvasAgg`` that belong to the :class:`Renderer`
instance: no pyplot, no global state and no display are involved. Only ``human`` mode touches
pyplot, and only when an interactive backend and a display are available.

What a frame shows
------------------
- each vehicle ``uuv_i`` as a coloured dot (one colour per vehicle) with its label and trail;
- the leader as a black star with a dashed grey trail;
- the communication links given to :meth:`Renderer.update` as grey lines between vehicles, and
  a dotted line from each vehicle that receives the leader to the leader;
- around each vehicle, the safety radius ``r_s`` (dashed circle) and the collision radius ``r_c``
  (solid circle). In 3-D both are drawn as circles in the horizontal (x-y) plane at the
  vehicle's depth rather than as wireframe spheres, which would cost far more to draw and clutter
  the view; the circles' projected size still reads as the true radius;
- vehicles flagged ``in_collision`` in red: filled ``r_c`` disc (2-D) or thick red ``r_c`` circle
  (3-D), and a red, enlarged marker;
- obstacles given to :meth:`Renderer.update` in grey, those a vehicle touches in red: filled
  circles in 2-D; in 3-D a sphere as its three great circles and a vertical cylinder as its two
  end circles and four vertical edges (an infinite one spans the z range of the view). A vehicle
  touching an obstacle is highlighted like a vehicle in collision (``show_fleet``);
- the simulation time in the title.

Axis limits follow the current fleet and leader: a cube (in 2-D a box with equal metres per pixel
on both axes) centred on their bounding box, with a margin of at least ``r_s`` so every safety
circle is inside the frame. Trails that leave this box are clipped (in 3-D through
``axlim_clip``, matplotlib >= 3.10).

Shapes and units follow ``docs/ARCHITECTURE.md``: ``N`` vehicles, ``S`` spatial dimensions
(``S = 3`` if ``dim == 3`` else ``2``), positions in metres, time in seconds.
"""

from __future__ import annotations

import inspect
import os
import sys
import warnings
from collections import deque
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from uuv_marl.errors import ConfigError

__all__ = ["Renderer", "display_available", "show_fleet"]

_DPI = 100.0
_CIRCLE_POINTS = 48
_COLLISION_COLOUR = "red"
_LEADER_COLOUR = "black"
_OBSTACLE_COLOUR = "0.45"
_OBSTACLE_VIEW = 2.0  # m: obstacles this close to a vehicle are kept in the view
_NON_INTERACTIVE = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})


def _current_backend() -> str | None:
    """The configured matplotlib backend name (lower case) without forcing a backend switch."""
    import matplotlib

    try:
        name = matplotlib.get_backend(auto_select=False)  # type: ignore[call-arg]
    except TypeError:  # matplotlib < 3.10 has no auto_select
        name = matplotlib.rcParams.get("backend")
    return None if name is None else str(name).lower()


def display_available() -> bool:
    """Whether a ``human`` window can be shown: a display exists and the backend is interactive.

    On Linux (and other X11/Wayland platforms) a display requires ``DISPLAY`` or
    ``WAYLAND_DISPLAY`` in the environment. Independently of the platform, a backend that is
    explicitly non-interactive (Agg, PDF, SVG, ...; set e.g. by ``MPLBACKEND=Agg``) cannot show
    a window. macOS and Windows always have a display unless the backend says otherwise.
    """
    if sys.platform not in ("darwin", "win32", "cygwin"):
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            return False
    backend = _current_backend()
    if backend is None:  # not chosen yet: matplotlib will pick an interactive one if it can
        return True
    return backend not in _NON_INTERACTIVE


def _circle_xy(radius: float) -> np.ndarray:
    """``(K, 2)`` points of a closed circle of ``radius`` metres around the origin."""
    angles = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_POINTS)
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def show_fleet(renderer: Renderer, fleet: Any, copy: int = 0) -> dict[str, Any]:
    """Record copy ``copy`` of a :class:`uuv_marl.fleet.Fleet` in ``renderer`` (positions,
    leader, the graph's links and the informed vehicles, the obstacles and those touched) and
    return the keyword arguments of its frame (``time`` and ``in_collision``: vehicles in
    contact with another vehicle or an obstacle) for :meth:`Renderer.rgb_array` /
    ``human``."""
    s, form = renderer.S, fleet.formation
    links, dropped = form.adjacency != 0, None
    comm = fleet.sim.comm
    if comm is not None:  # a configured link whose message did not arrive this step: dropped
        nb, _ = comm.split(fleet.sim_state.comm)
        fresh = np.asarray(nb.fresh)[..., copy] & np.asarray(nb.up)[..., copy]
        links, dropped = links & fresh, links & ~fresh
    obstacles, hit, touching = _obstacle_rows(fleet, copy)
    renderer.update(fleet.p[copy, :, :s], fleet.leader_p[copy, :s], links=links,
                    informed=form.leader_access, dropped=dropped, obstacles=obstacles,
                    obstacle_hit=hit)
    flags = fleet.contact[copy].any(axis=1)
    return {"time": float(fleet.t[copy]),
            "in_collision": flags if touching is None else flags | touching}


def _obstacle_rows(fleet: Any, copy: int) -> tuple[np.ndarray | None, np.ndarray | None,
                                                   np.ndarray | None]:
    """The obstacles of copy ``copy`` as :meth:`Renderer.update` takes them (rows centre,
    radius, half height), the obstacles touched and the vehicles touching one (all None
    without obstacles)."""
    obstacles = fleet.obstacles
    if obstacles is None:
        return None, None, None
    centre, radius = obstacles[0][copy], obstacles[1][copy]
    geo = fleet.sim.obstacles.geo
    half = np.where(np.asarray(geo.capped)[:, 0], np.asarray(geo.half)[:, 0],
                    np.where(np.asarray(geo.radial)[:, -1, 0] == 0, np.inf, 0.0))
    touch = fleet.obstacle_distance[copy] <= fleet.cfg.collision_radius  # (N, O)
    return (np.concatenate([centre, radius[:, None], half[:, None]], axis=1),
            touch.any(axis=0), touch.any(axis=1))


def _wireframe(row: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
    """One 3-D obstacle (a row centre, radius, half height) as a NaN-broken polyline: a
    sphere's three great circles, a cylinder's end circles and four vertical edges."""
    c, r, half = row[:3], row[3], row[4]
    ring = _circle_xy(r)  # (K, 2)
    gap = np.full((1, 3), np.nan)
    zero = np.zeros((len(ring), 1))
    if half == 0:  # a sphere: circles in the xy, xz and yz planes
        loops = [np.hstack([ring, zero]), np.hstack([ring[:, :1], zero, ring[:, 1:]]),
                 np.hstack([zero, ring])]
        return np.concatenate([x for loop in loops for x in (c + loop, gap)])
    lo, hi = (c[2] - half, c[2] + half) if np.isfinite(half) else (z_lo, z_hi)
    parts = [np.hstack([c[:2] + ring, np.full((len(ring), 1), z)]) for z in (lo, hi)]
    for angle in (0.0, 0.5 * np.pi, np.pi, 1.5 * np.pi):
        x, y = c[0] + r * np.cos(angle), c[1] + r * np.sin(angle)
        parts.append(np.array([[x, y, lo], [x, y, hi]]))
    return np.concatenate([x for part in parts for x in (part, gap)])


def _segments(a: np.ndarray, b: np.ndarray, s: int) -> np.ndarray:
    """Line segments a_k -> b_k (``(K, S)`` each) as one ``(3K + 1, S)`` polyline broken by
    NaN rows (one NaN row when K = 0: nothing drawn)."""
    out = np.full((3 * len(a) + 1, s), np.nan)
    out[0:-1:3], out[1:-1:3] = a, b
    return out


class Renderer:
    """Draws the fleet, the leader, their trails and the safety/collision radii.

    Args:
        dim: spatial model of the environment, ``2`` (top-down x-y) or ``3`` (mplot3d view).
        r_c: collision radius in metres (> 0), drawn as a solid circle around each vehicle.
        r_s: safety radius in metres (> 0), drawn as a dashed circle around each vehicle.
        width: frame width in pixels (>= 16).
        height: frame height in pixels (>= 16).
        trail_length: number of past states kept per trail (>= 0; 0 disables trails).

    The figure and its artists are created on the first frame and reused: later frames only
    update artist data, which is much faster than rebuilding the figure. They are rebuilt only
    when the number of vehicles changes (after :meth:`reset`).
    """

    def __init__(
        self,
        dim: int,
        r_c: float,
        r_s: float,
        width: int = 640,
        height: int = 480,
        trail_length: int = 200,
    ) -> None:
        if isinstance(dim, bool) or dim not in (2, 3):
            raise ConfigError("dim", dim, "2 or 3")
        for name, value in (("r_c", r_c), ("r_s", r_s)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise ConfigError(name, value, "a positive finite float (metres)")
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(name, value, "a positive finite float (metres)")
        for name, value, low in (("width", width, 16), ("height", height, 16),
                                 ("trail_length", trail_length, 0)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ConfigError(name, value, f"an int >= {low}")
        self.dim = int(dim)
        self.S = 3 if self.dim == 3 else 2
        self.r_c = float(r_c)
        self.r_s = float(r_s)
        self.width = int(width)
        self.height = int(height)
        self.trail_length = int(trail_length)
        self._trail: deque[np.ndarray] = deque(maxlen=self.trail_length)
        self._leader_trail: deque[np.ndarray] = deque(maxlen=self.trail_length)
        self._positions: np.ndarray | None = None
        self._leader: np.ndarray | None = None
        self._links: np.ndarray | None = None  # (N, N) bool, upper triangle drawn
        self._informed: np.ndarray | None = None  # (N,) bool
        self._dropped: np.ndarray | None = None  # (N, N) bool, drawn for i < j
        self._obstacles: np.ndarray | None = None  # (O, S + 2): centre, radius, half height
        self._obstacle_hit: np.ndarray | None = None  # (O,) bool
        self._o_drawn = 0
        self._fig: Figure | None = None
        self._canvas: FigureCanvasAgg | None = None
        self._ax: Any = None
        self._artists: dict[str, Any] = {}
        self._n_drawn: int | None = None
        self._human_fig: Any = None
        self._human_image: Any = None
        self._warned_headless = False

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Clear the trails and the current state (the next :meth:`update` may change ``N``)."""
        self._trail.clear()
        self._leader_trail.clear()
        self._positions = None
        self._leader = None

    def update(self, positions: np.ndarray, leader: np.ndarray, links: np.ndarray | None = None,
               informed: np.ndarray | None = None, dropped: np.ndarray | None = None,
               obstacles: np.ndarray | None = None,
               obstacle_hit: np.ndarray | None = None) -> None:
        """Record the current state and append it to the trails.

        Args:
            positions: ``(N, S)`` vehicle positions in metres, finite, ``N >= 1``.
            leader: ``(S,)`` leader position in metres, finite.
            links: ``(N, N)`` the communication links up now (nonzero: linked; drawn for
                i < j), or None (none drawn).
            informed: ``(N,)`` the vehicles that receive the leader now (nonzero), or None.
            dropped: ``(N, N)`` links of the graph whose message was lost, late or out of
                range at this step (drawn dashed red, i < j where either direction dropped),
                or None.
            obstacles: ``(O, S + 2)`` one row per obstacle: its centre (S, m), radius (m) and
                half height (m): 0 for a sphere or circle, > 0 for a capped vertical
                cylinder, inf for an infinite one; or None (none drawn).
            obstacle_hit: ``(O,)`` the obstacles a vehicle touches now (drawn red), or None.

        Raises:
            ValueError: a shape is wrong, a value is not finite, or ``N`` changed without
                :meth:`reset`.
        """
        pos = np.array(positions, dtype=np.float64, copy=True)
        if pos.ndim != 2 or pos.shape[0] < 1 or pos.shape[1] != self.S:
            raise ConfigError("positions", f"shape {pos.shape}",
                              f"shape (N, {self.S}) with N >= 1 for dim={self.dim}")
        if not np.all(np.isfinite(pos)):
            raise ConfigError("positions", "non-finite values", "finite metres")
        lead = np.array(leader, dtype=np.float64, copy=True)
        if lead.shape != (self.S,):
            raise ConfigError("leader", f"shape {lead.shape}",
                              f"shape ({self.S},) for dim={self.dim}")
        if not np.all(np.isfinite(lead)):
            raise ConfigError("leader", "non-finite values", "finite metres")
        if self._positions is not None and pos.shape[0] != self._positions.shape[0]:
            raise ConfigError("positions", f"shape {pos.shape}",
                              f"the same N as before ({self._positions.shape[0]}); "
                              "call reset() to change the number of vehicles")
        n = pos.shape[0]
        self._links = None if links is None else self._flags(links, (n, n), "links")
        self._informed = None if informed is None else self._flags(informed, (n,), "informed")
        self._dropped = None if dropped is None else self._flags(dropped, (n, n), "dropped")
        self._obstacles, self._obstacle_hit = None, None
        if obstacles is not None:
            obst = np.array(obstacles, dtype=np.float64, copy=True)
            ok = obst.ndim == 2 and obst.shape[1] == self.S + 2 and \
                np.all(np.isfinite(obst[:, :-1])) and np.all(obst[:, -1] >= 0) and \
                np.all(obst[:, self.S] > 0)
            if not ok:
                raise ConfigError("obstacles", f"shape {obst.shape}",
                                  f"shape (O, {self.S + 2}): finite centres, radii > 0, half "
                                  "heights >= 0 (inf: infinite)")
            self._obstacles = obst
            o = obst.shape[0]
            self._obstacle_hit = (np.zeros(o, dtype=bool) if obstacle_hit is None
                                  else self._flags(obstacle_hit, (o,), "obstacle_hit"))
        self._positions = pos
        self._leader = lead
        self._trail.append(pos)
        self._leader_trail.append(lead)

    @staticmethod
    def _flags(value: np.ndarray, shape: tuple[int, ...], name: str) -> np.ndarray:
        arr = np.asarray(value)
        if arr.shape != shape or not np.all(np.isfinite(arr.astype(np.float64))):
            raise ConfigError(name, f"shape {arr.shape}", f"shape {shape} of finite flags")
        return arr != 0

    @property
    def trail(self) -> tuple[np.ndarray, np.ndarray]:
        """The stored trails: ``(T, N, S)`` vehicle and ``(T, S)`` leader positions, metres.

        ``T <= trail_length``; oldest first.
        """
        if not self._trail:
            return np.zeros((0, 0, self.S)), np.zeros((0, self.S))
        return np.stack(self._trail), np.stack(self._leader_trail)

    # ----------------------------------------------------------------- drawing
    def _build(self, n: int) -> None:
        """Create the figure (once) and the per-vehicle artists for ``n`` vehicles."""
        if self._fig is None:
            self._fig = Figure(figsize=(self.width / _DPI, self.height / _DPI), dpi=_DPI)
            self._canvas = FigureCanvasAgg(self._fig)
        fig = self._fig
        fig.clear()
        if self.dim == 3:
            ax = fig.add_subplot(projection="3d")
            ax.set_box_aspect((1.0, 1.0, 1.0))
            ax.set_zlabel("z [m]")
        else:
            ax = fig.add_subplot()
            ax.grid(True, alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        self._ax = ax

        import matplotlib

        cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20" if n <= 20 else "hsv"]
        colours = [cmap(i % cmap.N) if n <= 20 else cmap(i / n) for i in range(n)]
        zeros = np.zeros(self.S)
        art: dict[str, Any] = {"colours": colours, "trails": [], "markers": [], "labels": [],
                               "safety": [], "collision": []}

        clip: dict[str, bool] = {}
        if self.dim == 3 and "axlim_clip" in inspect.signature(ax.plot).parameters:
            clip = {"axlim_clip": True}  # matplotlib >= 3.10: hide 3-D points outside the box

        def line(**kw: Any) -> Any:
            return ax.plot(*([[0.0]] * self.S), **clip, **kw)[0]

        for i, colour in enumerate(colours):
            art["trails"].append(line(color=colour, lw=1.0, alpha=0.6))
            if self.dim == 3:
                art["safety"].append(line(color=colour, lw=0.8, ls="--", alpha=0.7))
                art["collision"].append(line(color=colour, lw=1.2))
            else:
                from matplotlib.patches import Circle

                art["safety"].append(ax.add_patch(Circle((0.0, 0.0), self.r_s, fill=False,
                                                         ec=colour, lw=0.8, ls="--", alpha=0.7)))
                art["collision"].append(ax.add_patch(Circle((0.0, 0.0), self.r_c, fill=False,
                                                            ec=colour, lw=1.2)))
            art["markers"].append(line(color=colour, marker="o", ms=7, ls="none",
                                       label=f"uuv_{i}" if n <= 10 else None))
            art["labels"].append(ax.text(*zeros, f"  uuv_{i}", fontsize=7, color=colour, **clip))
        art["links"] = line(color="0.55", lw=0.8, alpha=0.8)
        art["leader_links"] = line(color=_LEADER_COLOUR, lw=0.6, ls=":", alpha=0.5)
        art["dropped"] = line(color=_COLLISION_COLOUR, lw=0.8, ls="--", alpha=0.6)
        art["leader_trail"] = line(color="0.4", lw=1.0, ls=":")
        art["leader"] = line(color=_LEADER_COLOUR, marker="*", ms=14, ls="none", label="leader")
        o = 0 if self._obstacles is None else len(self._obstacles)
        if self.dim == 3:
            art["obstacles"] = line(color=_OBSTACLE_COLOUR, lw=0.9)
            art["obstacles_hit"] = line(color=_COLLISION_COLOUR, lw=1.6)
        else:
            from matplotlib.patches import Circle

            art["obstacles"] = [ax.add_patch(Circle((0.0, 0.0), 1.0, fc=_OBSTACLE_COLOUR,
                                                    ec="0.3", alpha=0.45)) for _ in range(o)]
        self._o_drawn = o
        ax.legend(loc="upper left", fontsize=7, ncol=2 if n > 5 else 1, framealpha=0.6)
        self._artists = art
        self._n_drawn = n

    def _set_line(self, artist: Any, xyz: np.ndarray) -> None:
        """Set a line's data from ``(K, S)`` points."""
        if self.dim == 3:
            artist.set_data_3d(xyz[:, 0], xyz[:, 1], xyz[:, 2])
        else:
            artist.set_data(xyz[:, 0], xyz[:, 1])

    def _set_limits(self, pos: np.ndarray, lead: np.ndarray) -> None:
        """Limits around fleet, leader and the obstacles within ``_OBSTACLE_VIEW`` m of a
        vehicle (equal scale on all axes), margin at least ``r_s``."""
        pts = np.vstack([pos, lead[None, :]] + self._near_obstacle_points(pos))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        half = 0.5 * float(np.max(hi - lo))
        half = half * 1.1 + max(self.r_s, self.r_c) * 1.2 + 1e-6
        ax = self._ax
        if self.dim == 3:
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(centre[2] - half, centre[2] + half)
            return
        # 2-D: widen the longer side of the axes box so that one metre is as long on x as on y
        box = ax.get_position()
        ratio = (box.width * self.width) / max(box.height * self.height, 1e-9)
        half_x, half_y = half * max(ratio, 1.0), half * max(1.0 / ratio, 1.0)
        ax.set_xlim(centre[0] - half_x, centre[0] + half_x)
        ax.set_ylim(centre[1] - half_y, centre[1] + half_y)

    def _near_obstacle_points(self, pos: np.ndarray) -> list[np.ndarray]:
        """The extreme points c ± r of the obstacles whose surface (ball distance, a bound
        for cylinders) is within ``_OBSTACLE_VIEW`` m of a vehicle: [] or one (2K, S)."""
        obst = self._obstacles
        if obst is None or not len(obst):
            return []
        s = self.S
        c, r = obst[:, :s], obst[:, s]
        gap = np.linalg.norm(pos[:, None, :2] - c[None, :, :2], axis=-1) - r[None]
        near = gap.min(axis=0) <= _OBSTACLE_VIEW
        if not near.any():
            return []
        box = np.zeros((1, s))
        box[0, :2] = 1.0
        return [np.vstack([c[near] - r[near, None] * box, c[near] + r[near, None] * box])]

    def _link_segments(self, pos: np.ndarray, flags: np.ndarray | None) -> np.ndarray:
        """Each flagged pair i < j (either direction) as a segment p_i -> p_j
        (:func:`_segments`)."""
        pairs = np.zeros((len(pos),) * 2, bool) if flags is None else flags | flags.T
        i, j = np.nonzero(np.triu(pairs, 1))
        return _segments(pos[i], pos[j], self.S)

    def _leader_segments(self, pos: np.ndarray, lead: np.ndarray) -> np.ndarray:
        """A segment from each informed vehicle to the leader."""
        ends = pos[np.zeros(len(pos), bool) if self._informed is None else self._informed]
        return _segments(ends, np.broadcast_to(lead, ends.shape), self.S)

    def _validate_collision(self, in_collision: np.ndarray | None, n: int) -> np.ndarray:
        """``(N,)`` bool collision flags (all False when ``None``)."""
        if in_collision is None:
            return np.zeros(n, dtype=bool)
        flags = np.asarray(in_collision)
        if flags.shape != (n,):
            raise ConfigError("in_collision", f"shape {flags.shape}", f"shape ({n},) of bool")
        if flags.dtype != bool:
            if not np.issubdtype(flags.dtype, np.number) or not np.all(np.isin(flags, (0, 1))):
                raise ConfigError("in_collision", f"dtype {flags.dtype}", "bool (or 0/1) flags")
            flags = flags.astype(bool)
        return flags

    def rgb_array(self, time: float | None = None,
                  in_collision: np.ndarray | None = None) -> np.ndarray:
        """Draw the last state recorded by :meth:`update`.

        Args:
            time: simulation time in seconds shown in the title (omitted when ``None``).
            in_collision: ``(N,)`` bool, vehicles to highlight as colliding (``None``: none).

        Returns:
            ``(height, width, 3)`` uint8 RGB frame.

        Raises:
            RuntimeError: :meth:`update` has not been called since construction or reset.
            ValueError: ``in_collision`` has the wrong shape or dtype.
        """
        if self._positions is None or self._leader is None:
            raise RuntimeError("Renderer.rgb_array: call update(positions, leader) first")
        pos, lead = self._positions, self._leader
        n = pos.shape[0]
        flags = self._validate_collision(in_collision, n)
        o = 0 if self._obstacles is None else len(self._obstacles)
        if self._fig is None or self._n_drawn != n or self._o_drawn != o:
            self._build(n)
        art = self._artists
        trail, leader_trail = self.trail
        circle = _circle_xy(1.0)  # (K, 2)
        for i in range(n):
            colour = art["colours"][i]
            hit = bool(flags[i])
            self._set_line(art["trails"][i], trail[:, i, :] if len(trail) else pos[i:i + 1])
            self._set_line(art["markers"][i], pos[i:i + 1])
            marker = art["markers"][i]
            marker.set_markersize(10 if hit else 7)
            marker.set_markeredgecolor(_COLLISION_COLOUR if hit else colour)
            marker.set_markeredgewidth(2.0 if hit else 1.0)
            label = art["labels"][i]
            if self.dim == 3:
                label.set_position_3d(tuple(pos[i]))
                for key, radius in (("safety", self.r_s), ("collision", self.r_c)):
                    ring = np.empty((circle.shape[0], 3))
                    ring[:, :2] = pos[i, :2] + radius * circle
                    ring[:, 2] = pos[i, 2]
                    self._set_line(art[key][i], ring)
                coll = art["collision"][i]
                coll.set_color(_COLLISION_COLOUR if hit else colour)
                coll.set_linewidth(3.0 if hit else 1.2)
            else:
                label.set_position((pos[i, 0], pos[i, 1]))
                art["safety"][i].set_center((pos[i, 0], pos[i, 1]))
                coll = art["collision"][i]
                coll.set_center((pos[i, 0], pos[i, 1]))
                coll.set_fill(hit)
                coll.set_facecolor((1.0, 0.0, 0.0, 0.35))
                coll.set_edgecolor(_COLLISION_COLOUR if hit else colour)
                coll.set_linewidth(2.5 if hit else 1.2)
        self._set_line(art["links"], self._link_segments(pos, self._links))
        self._set_line(art["dropped"], self._link_segments(pos, self._dropped))
        self._set_line(art["leader_links"], self._leader_segments(pos, lead))
        self._set_line(art["leader_trail"], leader_trail if len(leader_trail) else lead[None])
        self._set_line(art["leader"], lead[None])
        self._set_limits(pos, lead)
        self._draw_obstacles()
        title = [] if time is None else [f"t = {float(time):.2f} s"]
        if flags.any():
            title.append(f"collision: {', '.join(f'uuv_{i}' for i in np.flatnonzero(flags))}")
        self._ax.set_title("   ".join(title), fontsize=10,
                           color=_COLLISION_COLOUR if flags.any() else "black")
        assert self._canvas is not None
        self._canvas.draw()
        frame = np.asarray(self._canvas.buffer_rgba())[:, :, :3]
        return self._fit(frame)

    def _draw_obstacles(self) -> None:
        """Update the obstacle artists (after the limits: an infinite cylinder spans the
        view's z range)."""
        art, obst = self._artists, self._obstacles
        if obst is None or not len(obst):
            if self.dim == 3:
                for key in ("obstacles", "obstacles_hit"):
                    self._set_line(art[key], np.full((1, 3), np.nan))
            return
        hit = self._obstacle_hit if self._obstacle_hit is not None else np.zeros(len(obst), bool)
        if self.dim == 2:
            for patch, row, red in zip(art["obstacles"], obst, hit, strict=True):
                patch.set_center((row[0], row[1]))
                patch.set_radius(row[2])
                patch.set_facecolor(_COLLISION_COLOUR if red else _OBSTACLE_COLOUR)
            return
        z_lo, z_hi = self._ax.get_zlim()
        for key, rows in (("obstacles", obst[~hit]), ("obstacles_hit", obst[hit])):
            parts = [_wireframe(row, z_lo, z_hi) for row in rows]
            self._set_line(art[key], np.concatenate(parts) if parts else np.full((1, 3), np.nan))

    def _fit(self, frame: np.ndarray) -> np.ndarray:
        """Crop or pad (white) a frame to exactly ``(height, width, 3)`` uint8 (rounding guard)."""
        h, w = frame.shape[:2]
        if (h, w) == (self.height, self.width):
            return np.ascontiguousarray(frame, dtype=np.uint8)
        out = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        hh, ww = min(h, self.height), min(w, self.width)
        out[:hh, :ww] = frame[:hh, :ww]
        return out

    def human(self, time: float | None = None, in_collision: np.ndarray | None = None) -> None:
        """Show the current frame in a matplotlib window ('human' render mode).

        Without a display or with a non-interactive backend (see :func:`display_available`),
        this warns once per renderer and returns without drawing. Errors from the GUI toolkit
        are turned into the same single warning.
        """
        if not display_available():
            self._warn_headless("no display is available or the matplotlib backend "
                                f"({_current_backend()!r}) is non-interactive")
            return
        frame = self.rgb_array(time=time, in_collision=in_collision)
        try:
            import matplotlib.pyplot as plt

            if self._human_fig is None or not plt.fignum_exists(self._human_fig.number):
                self._human_fig = plt.figure(figsize=(self.width / _DPI, self.height / _DPI),
                                             dpi=_DPI)
                ax = self._human_fig.add_axes((0.0, 0.0, 1.0, 1.0))
                ax.set_axis_off()
                self._human_image = ax.imshow(frame)
                plt.show(block=False)
            else:
                self._human_image.set_data(frame)
            self._human_fig.canvas.draw_idle()
            plt.pause(0.001)
        except Exception as exc:  # noqa: BLE001 - toolkit errors (TclError, ...) share no base
            self._warn_headless(f"showing the window failed ({type(exc).__name__}: {exc})")

    def _warn_headless(self, reason: str) -> None:
        """Emit the headless warning once per renderer."""
        if not self._warned_headless:
            self._warned_headless = True
            warnings.warn(f"render_mode='human': {reason}; nothing is shown. "
                          "Use render_mode='rgb_array' on headless machines.",
                          RuntimeWarning, stacklevel=3)

    def close(self) -> None:
        """Release the figure (and the human window if one was opened)."""
        if self._human_fig is not None:
            try:
                import matplotlib.pyplot as plt

                plt.close(self._human_fig)
            except Exception as exc:  # noqa: BLE001  # pragma: no cover - best-effort teardown
                warnings.warn(f"closing the render window failed: {exc}", RuntimeWarning,
                              stacklevel=2)
        self._human_fig = None
        self._human_image = None
        if self._fig is not None:
            self._fig.clear()
        self._fig = None
        self._canvas = None
        self._ax = None
        self._artists = {}
        self._n_drawn = None
