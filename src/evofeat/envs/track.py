"""The racecar's closed track, generated from a seed (DESIGN §6.1), and where a point lies on it.

The track used in pybullet's racecar demos is not in the pip package, so evofeat makes its own:
a smooth closed centreline about 200 m long (≈2 m per section, the demos' scale) with left and
right turns, one of them tight (radius 4–6 m), a corridor 1.65 m wide between walls 0.8 m high.
Pure numpy, so the geometry can be built, checked and tested without a physics engine.

How a track is made: a periodic cubic spline through 9–12 control points at jittered angles
and random distances around a centre, resampled at equal arc length and scaled to 200 m. Spline
candidates are drawn from `numpy.random.default_rng(seed)` until one meets every requirement
(tightest radius 4–6 m, at least 7 turns of which 2 to the right, 1 m of open ground between
parts of the corridor that pass each other), so a seed always gives the same track. The track
runs counter-clockwise: the inner wall is on the left.

The default track is seed 0 (`DEFAULT_TRACK_SEED`): 200 m, within a 56 × 66 m square; 7 turns
tighter than 15 m radius, 5 left (tightest 4.7 m, turning 72°) and 2 right (8.0 m and 8.4 m).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

DEFAULT_TRACK_SEED = 0
TRACK_LENGTH = 200.0  # m
CORRIDOR_WIDTH = 1.65  # m between the wall faces
WALL_HEIGHT = 0.8  # m
WALL_THICKNESS = 0.1  # m: solid walls, so a fast wheel cannot slip through a single triangle
N_SECTIONS = 110
SAMPLE_SPACING = 0.2  # m between centreline samples (1000 samples)

TIGHT_RADIUS = (4.0, 6.0)  # m: the tightest turn of every track lies in this range
TURN_RADIUS = 15.0  # m: curvature above 1/TURN_RADIUS counts as a turn (see `Track.turns`)
MIN_TURNS = 7  # turns on every track,
MIN_RIGHT_TURNS = 2  # of which at least this many to the right
CLEARANCE = 1.0  # m of open ground between the walls of parts of the track that pass each other
MAX_CANDIDATES = 10_000

_PROJECTION_WINDOW = 25  # samples (±5 m) searched around the previous projection


@dataclass(frozen=True)
class WallMesh:
    """A triangle mesh: `vertices` (m, 3) in metres, `indices` (t, 3) into them, and unit vertex
    `normals` (m, 3) pointing out of the wall (for drawing only: collisions need none)."""

    vertices: np.ndarray
    indices: np.ndarray
    normals: np.ndarray


@dataclass(frozen=True)
class Turn:
    """A stretch of the centreline curving more than 1/TURN_RADIUS to one side."""

    direction: str  # "left" or "right"
    start_s: float
    end_s: float
    min_radius: float
    angle_deg: float  # how far the heading turns over the stretch


@dataclass(frozen=True)
class Projection:
    s: float  # arc length of the nearest centreline point, in [0, length)
    lateral: float  # signed distance from the centreline, + = left of the driving direction
    index: int  # centreline segment of the nearest point; pass it back as the next search hint


@dataclass(frozen=True, eq=False)
class Track:
    """A closed track: `points` (n, 2) sampled at equal arc length, the segment from the last to
    the first closing the loop; `s` (n + 1,) cumulative arc length with s[n] = length."""

    seed: int
    points: np.ndarray
    s: np.ndarray
    tangents: np.ndarray  # (n, 2) unit direction of segment i, from points[i] to points[i + 1]
    curvature: np.ndarray  # (n,) 1/m at points[i], + = turning left
    inner_wall: WallMesh  # left of the driving direction
    outer_wall: WallMesh

    @property
    def length(self) -> float:
        return float(self.s[-1])

    @property
    def section_boundaries(self) -> np.ndarray:
        """The arc lengths where sections start, N_SECTIONS + 1 values from 0 to `length`."""
        return np.linspace(0.0, self.length, N_SECTIONS + 1)

    def section_of(self, s: float) -> int:
        """Section k = ⌊N_SECTIONS · s / length⌋ of an arc length (taken modulo the length)."""
        return int(N_SECTIONS * (s % self.length) / self.length) % N_SECTIONS

    @property
    def min_radius(self) -> float:
        return float(1.0 / np.abs(self.curvature).max())

    def walls(self) -> WallMesh:
        """Both walls as one mesh, as the physics engine wants them (one static body)."""
        inner, outer = self.inner_wall, self.outer_wall
        return WallMesh(
            np.concatenate([inner.vertices, outer.vertices]),
            np.concatenate([inner.indices, outer.indices + len(inner.vertices)]),
            np.concatenate([inner.normals, outer.normals]),
        )

    def pose_at(self, s: float, lateral: float = 0.0) -> tuple[np.ndarray, float]:
        """The point at arc length `s`, `lateral` metres to the left, and the heading of the
        centreline there (radians)."""
        s = s % self.length
        i = min(int(np.searchsorted(self.s, s, side="right")) - 1, len(self.points) - 1)
        tangent = self.tangents[i]
        left = np.array([-tangent[1], tangent[0]])
        centre = self.points[i] + (s - self.s[i]) * tangent
        return centre + lateral * left, float(np.arctan2(tangent[1], tangent[0]))

    def project(self, point: np.ndarray, hint: int | None = None) -> Projection:
        """The nearest point of the centreline to `point` (x, y). With `hint` (the index of the
        previous projection) only the ±5 m around it are searched, which is what makes this cheap
        enough for every control step. The whole track is searched without a hint, and when what
        the window gives cannot be right: the nearest point lies at its edge (the point moved
        further than expected) or further away than the corridor is wide (a wrong hint)."""
        n = len(self.points)
        if hint is None:
            return self._nearest(point, np.arange(n))
        window = (hint + np.arange(-_PROJECTION_WINDOW, _PROJECTION_WINDOW + 1)) % n
        found = self._nearest(point, window)
        offset = (found.index - hint + n // 2) % n - n // 2
        if abs(offset) >= _PROJECTION_WINDOW or abs(found.lateral) > CORRIDOR_WIDTH:
            return self._nearest(point, np.arange(n))
        return found

    def _nearest(self, point: np.ndarray, segments: np.ndarray) -> Projection:
        start = self.points[segments]
        seg_len = self.s[segments + 1] - self.s[segments]
        tangent = self.tangents[segments]
        rel = np.asarray(point, dtype=float)[:2] - start
        along = np.clip(rel[:, 0] * tangent[:, 0] + rel[:, 1] * tangent[:, 1], 0.0, seg_len)
        dx = rel[:, 0] - along * tangent[:, 0]
        dy = rel[:, 1] - along * tangent[:, 1]
        j = int(np.argmin(dx * dx + dy * dy))
        lateral = tangent[j, 0] * rel[j, 1] - tangent[j, 1] * rel[j, 0]
        s = float(self.s[segments[j]] + along[j]) % self.length
        return Projection(s, float(lateral), int(segments[j]))

    def turns(self, radius: float = TURN_RADIUS) -> list[Turn]:
        """The maximal stretches curving more than 1/radius to one side, in driving order."""
        return _turns(self.curvature, self.s, radius)


class SectionProgress:
    """Progress over the track's sections, unwrapped across laps, for the racecar's reward: +1
    for each section entered beyond the furthest one reached, nothing for rocking back and forth
    over a boundary or for driving backwards (which has to be made up before it pays again)."""

    def __init__(self, section: int, n_sections: int = N_SECTIONS) -> None:
        self.n_sections = n_sections
        self.section = section
        self.progress = 0  # sections moved forward since the start, net of moves backward
        self.best = 0  # the furthest progress reached

    def advance(self, section: int) -> int:
        """Move to `section` (the car's section now) and return the reward it earns."""
        n = self.n_sections
        # the change of section taken the short way round, so crossing the start line is ±1
        self.progress += (section - self.section + n // 2) % n - n // 2
        self.section = section
        gained = max(0, self.progress - self.best)
        self.best = max(self.best, self.progress)
        return gained

    @property
    def laps(self) -> int:
        """Whole laps completed since the start."""
        return self.best // self.n_sections


@functools.lru_cache(maxsize=8)
def make_track(seed: int = DEFAULT_TRACK_SEED) -> Track:
    """The track of a seed: the first spline candidate drawn from the seed's generator that meets
    every requirement. Cached (a track is immutable), since every environment instance asks."""
    rng = np.random.default_rng(seed)
    for _ in range(MAX_CANDIDATES):
        points = _candidate_centreline(rng)
        curvature = _curvature(points)
        if _acceptable(points, curvature):
            return _build(seed, points, curvature)
    raise RuntimeError(f"no acceptable track for seed {seed} in {MAX_CANDIDATES} candidates")


def _candidate_centreline(rng: np.random.Generator) -> np.ndarray:
    n = int(rng.integers(9, 13))
    angles = 2 * np.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
    radii = rng.uniform(0.4, 1.0, n)
    control = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1)
    return _resample(_PeriodicSpline(control), SAMPLE_SPACING)


class _PeriodicSpline:
    """A C² closed cubic spline through control points at knots 0, 1, …, n−1 (back to 0 at n)."""

    def __init__(self, control: np.ndarray) -> None:
        n = len(control)
        # second derivatives m solve the circulant system m[i-1] + 4 m[i] + m[i+1] = 6 Δ²y[i]
        eigenvalues = 4 + 2 * np.cos(2 * np.pi * np.arange(n) / n)
        rhs = 6 * (np.roll(control, -1, 0) - 2 * control + np.roll(control, 1, 0))
        self.m = np.real(np.fft.ifft(np.fft.fft(rhs, axis=0) / eigenvalues[:, None], axis=0))
        self.y = control
        self.n = n

    def __call__(self, u: np.ndarray) -> np.ndarray:
        i = np.minimum(np.floor(u).astype(int), self.n - 1)
        t = (u - i)[:, None]
        j = (i + 1) % self.n
        w = 1 - t
        return w * self.y[i] + t * self.y[j] + ((w**3 - w) * self.m[i] + (t**3 - t) * self.m[j]) / 6


def _resample(spline: _PeriodicSpline, spacing: float) -> np.ndarray:
    """Points of the spline at equal arc length (to ~1e-6 m), scaled so its length is TRACK_LENGTH:
    the arc length is tabulated on a fine grid of the parameter, inverted by interpolation, and
    the spline evaluated exactly there, so the samples lie on the smooth curve."""
    u = np.linspace(0.0, spline.n, 256 * spline.n + 1)
    dense = spline(u)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(dense, axis=0), axis=1))])
    count = round(TRACK_LENGTH / spacing)
    points = spline(np.interp(np.arange(count) * s[-1] / count, s, u))
    points -= points.mean(axis=0)
    # the chords of the polyline are a hair shorter than the arcs: rescale to the exact length
    return points * (TRACK_LENGTH / _polyline_length(points))


def _polyline_length(points: np.ndarray) -> float:
    return float(_arc_lengths(points)[-1])


def _curvature(points: np.ndarray) -> np.ndarray:
    """Discrete curvature: turning angle at each vertex over the mean length of its two segments."""
    d = np.roll(points, -1, 0) - points
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.angle(np.exp(1j * (heading - np.roll(heading, 1))))
    seg = np.linalg.norm(d, axis=1)
    return turn / (0.5 * (seg + np.roll(seg, 1)))


def _turns(curvature: np.ndarray, s: np.ndarray, radius: float) -> list[Turn]:
    side = np.where(curvature >= 1.0 / radius, 1, np.where(curvature <= -1.0 / radius, -1, 0))
    if np.all(side == side[0]):
        return []
    # scan from a change of side, so that no turn is cut in two where the indices wrap
    first = int(np.flatnonzero(side != side[0])[0])
    order = np.roll(np.arange(len(side)), -first)
    breaks = np.flatnonzero(np.diff(side[order])) + 1
    ds = np.diff(s)
    turns = []
    for run in np.split(order, breaks):
        if side[run[0]] != 0:
            k = curvature[run]
            turns.append(
                Turn(
                    "left" if side[run[0]] > 0 else "right",
                    float(s[run[0]]),
                    float(s[run[-1] + 1]),
                    float(1.0 / np.abs(k).max()),
                    float(np.degrees(np.sum(k * ds[run]))),
                )
            )
    return sorted(turns, key=lambda turn: turn.start_s)


def _signed_area(points: np.ndarray) -> float:
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _acceptable(points: np.ndarray, curvature: np.ndarray) -> bool:
    min_radius = 1.0 / np.abs(curvature).max()
    if not TIGHT_RADIUS[0] <= min_radius <= TIGHT_RADIUS[1] or _signed_area(points) <= 0:
        return False
    turns = _turns(curvature, _arc_lengths(points), TURN_RADIUS)
    rights = sum(turn.direction == "right" for turn in turns)
    if len(turns) < MIN_TURNS or rights < MIN_RIGHT_TURNS:
        return False
    return min_wall_gap(points) >= CLEARANCE


def _arc_lengths(points: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.roll(points, -1, 0) - points, axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def min_wall_gap(points: np.ndarray) -> float:
    """Open ground between the walls of parts of the track that come close on the ground
    (negative: the corridor overlaps itself). Only parts more than π·r_min apart along the track
    are compared: a curve whose radius never drops below r_min cannot bring nearer parts closer
    than a circle of radius r_min would (Schur's comparison theorem), and r_min is far above the
    half-width of the corridor."""
    n = len(points)
    min_radius = 1.0 / np.abs(_curvature(points)).max()
    local = int(np.ceil(np.pi * min_radius / (TRACK_LENGTH / n)))
    half_outer = CORRIDOR_WIDTH / 2 + WALL_THICKNESS
    gap = np.inf
    idx = np.arange(n)
    for i in range(0, n, 100):  # blocks of rows keep the distance matrix small
        rows = idx[i : i + 100]
        d = np.linalg.norm(points[rows, None] - points[None, :], axis=2)
        sep = np.abs(rows[:, None] - idx[None, :])
        far = np.minimum(sep, n - sep) > local
        gap = min(gap, float(d[far].min()) - 2 * half_outer)
    return gap


def _build(seed: int, points: np.ndarray, curvature: np.ndarray) -> Track:
    d = np.roll(points, -1, 0) - points
    seg = np.linalg.norm(d, axis=1)
    tangents = d / seg[:, None]
    s = _arc_lengths(points)
    # offset the walls along the bisector of the two segments meeting at each sample, stretched
    # (a miter) so that every wall segment lies exactly half a corridor from its centreline one
    bisector = tangents + np.roll(tangents, 1, 0)
    bisector /= np.linalg.norm(bisector, axis=1, keepdims=True)
    miter = 1.0 / np.sum(bisector * tangents, axis=1, keepdims=True)
    left = miter * np.stack([-bisector[:, 1], bisector[:, 0]], axis=1)
    half = CORRIDOR_WIDTH / 2
    inner = _wall(points + half * left, points + (half + WALL_THICKNESS) * left)
    outer = _wall(points - half * left, points - (half + WALL_THICKNESS) * left)
    for a in (points, s, tangents, curvature, *vars(inner).values(), *vars(outer).values()):
        a.flags.writeable = False
    return Track(seed, points, s, tangents, curvature, inner, outer)


def _wall(face: np.ndarray, back: np.ndarray) -> WallMesh:
    """A closed wall band: the face toward the corridor, the top, and the back, as triangles."""
    n = len(face)
    z0, z1 = np.zeros((n, 1)), np.full((n, 1), WALL_HEIGHT)
    # per sample: 0 face bottom, 1 face top, 2 back top, 3 back bottom
    vertices = np.stack(
        [np.hstack([face, z0]), np.hstack([face, z1]), np.hstack([back, z1]), np.hstack([back, z0])], axis=1
    ).reshape(-1, 3)
    i = 4 * np.arange(n)[:, None]
    j = 4 * ((np.arange(n) + 1) % n)[:, None]
    quads = []
    for a, b in ((0, 1), (1, 2), (2, 3)):  # face, top, back: each a quad between samples i and j
        quads.append(np.hstack([i + a, j + a, j + b]))
        quads.append(np.hstack([i + a, j + b, i + b]))
    indices = np.stack(quads, axis=1).reshape(-1, 3).astype(np.int32)
    # a top vertex is shared by a vertical side and the top: its normal leans between the two
    out = np.hstack([face - back, np.zeros((n, 1))]) / WALL_THICKNESS  # toward the corridor
    up = np.array([0.0, 0.0, 1.0])
    normals = np.stack([out, (out + up) / np.sqrt(2), (up - out) / np.sqrt(2), -out], axis=1).reshape(-1, 3)
    return WallMesh(vertices, indices, normals)
