"""The generated racecar track and its section bookkeeping against DESIGN §6.1."""

import numpy as np
import pytest

from evofeat.envs.track import (
    CLEARANCE,
    CORRIDOR_WIDTH,
    N_SECTIONS,
    WALL_HEIGHT,
    SectionProgress,
    make_track,
    min_wall_gap,
)


@pytest.fixture(scope="module")
def track():
    return make_track()


def test_the_track_is_a_closed_loop_of_200_m_cut_into_110_equal_sections(track):
    seg = np.linalg.norm(np.roll(track.points, -1, 0) - track.points, axis=1)
    assert seg.max() < 0.21 and seg.min() > 0.19  # equal spacing, including the closing segment
    assert track.length == pytest.approx(200.0, abs=1e-6)
    assert track.length == pytest.approx(seg.sum())
    bounds = track.section_boundaries
    assert len(bounds) == N_SECTIONS + 1 == 111
    np.testing.assert_allclose(np.diff(bounds), track.length / 110)
    for k in range(N_SECTIONS):
        assert track.section_of(bounds[k] + 1e-6) == k
        assert track.section_of(bounds[k + 1] - 1e-6) == k
    assert track.section_of(track.length + 0.5) == 0  # arc length wraps around


def test_walls_stand_half_a_corridor_either_side_and_are_08_m_high(track):
    for wall, side in ((track.inner_wall, 1), (track.outer_wall, -1)):
        z = wall.vertices[:, 2]
        assert set(np.unique(z)) == {0.0, WALL_HEIGHT}
        faces = wall.vertices.reshape(-1, 4, 3)[:, 0, :2]  # the side facing the corridor
        laterals = np.array([track.project(p).lateral for p in faces[::5]])
        np.testing.assert_allclose(laterals, side * CORRIDOR_WIDTH / 2, atol=1e-6)
        assert wall.indices.max() < len(wall.vertices)
    mesh = track.walls()
    assert len(mesh.vertices) == len(track.inner_wall.vertices) + len(track.outer_wall.vertices)


def _circumradius(a, b, c):
    ab, bc, ca = np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    return ab * bc * ca / (2 * np.abs(cross))


def test_left_and_right_turns_and_a_tight_one(track):
    turns = track.turns()
    assert {t.direction for t in turns} == {"left", "right"}
    assert 4.0 <= track.min_radius <= 6.0
    # measured independently: circles through points 2 m apart
    p = track.points
    radius = _circumradius(np.roll(p, 10, 0), p, np.roll(p, -10, 0))
    assert 3.8 <= radius.min() <= 6.2
    # the heading turns once around, counter-clockwise
    total = np.sum(track.curvature * np.diff(track.s))
    assert total == pytest.approx(2 * np.pi, abs=1e-6)


def _segments_cross(p, q):
    """Whether any segment p[i]→p[i+1] crosses any q[j]→q[j+1] (closed polylines), sharing no end."""
    a, b = p, np.roll(p, -1, 0)
    c, d = q, np.roll(q, -1, 0)

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])

    for i in range(0, len(a), 100):
        A, B = a[i : i + 100, None], b[i : i + 100, None]
        o1, o2 = orient(A, B, c[None]), orient(A, B, d[None])
        o3, o4 = orient(c[None], d[None], A), orient(c[None], d[None], B)
        crossing = (o1 * o2 < 0) & (o3 * o4 < 0)
        if crossing.any():
            return True
    return False


@pytest.mark.parametrize("seed", [0, 1])
def test_the_corridor_does_not_cross_itself(seed):
    track = make_track(seed)
    assert min_wall_gap(track.points) >= CLEARANCE
    # independently: none of the wall outlines (face and back of both walls) crosses another one
    outlines = [w.vertices.reshape(-1, 4, 3)[:, k, :2] for w in (track.inner_wall, track.outer_wall) for k in (0, 3)]
    outlines.append(track.points)
    for i, p in enumerate(outlines):
        for q in outlines[i + 1 :]:
            assert not _segments_cross(p, q)
    # a single outline crossing itself would show as segments crossing their own polyline
    # (adjacent segments share an end and never count as crossing)
    for p in outlines:
        assert not _segments_cross(p, p)


def test_the_overlap_check_catches_a_figure_of_eight():
    t = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    eight = np.stack([np.sin(t), np.sin(t) * np.cos(t)], axis=1)
    eight *= 200.0 / np.linalg.norm(np.roll(eight, -1, 0) - eight, axis=1).sum()
    assert min_wall_gap(eight) < 0


def test_a_seed_always_gives_the_same_track_and_another_seed_another_one():
    build = make_track.__wrapped__  # past the cache
    a, b = build(0), build(0)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.walls().vertices, b.walls().vertices)
    other = build(1)
    assert other.points.shape == a.points.shape and not np.allclose(other.points, a.points)


def test_projection_finds_arc_length_and_lateral_offset(track):
    rng = np.random.default_rng(0)
    hint = None
    for s, lateral in zip(rng.uniform(0, track.length, 50), rng.uniform(-0.8, 0.8, 50)):
        point, _ = track.pose_at(s, lateral)
        for h in (None, hint, (hint or 0) + 500):  # no hint, a hint far off, a wrong one
            where = track.project(point, h)
            assert where.lateral == pytest.approx(lateral, abs=1e-3)
            assert (where.s - s + 1) % track.length - 1 == pytest.approx(0.0, abs=0.05)
        hint = where.index
    # following a moving point with the hint gives the same as searching the whole track
    for s in np.arange(0.0, 2 * track.length, 0.15):
        point, _ = track.pose_at(s, 0.4)
        where = track.project(point, hint)
        hint = where.index
        assert where.s == pytest.approx(track.project(point).s, abs=1e-9)


def test_progress_pays_one_per_new_section_across_laps():
    progress = SectionProgress(105)
    sections = [(105 + i) % 110 for i in range(1, 231)]  # over two laps, crossing the start twice
    rewards = [progress.advance(k) for k in sections]
    assert rewards == [1] * 230
    assert progress.laps == 2 and progress.best == 230 and progress.section == sections[-1]


def test_progress_pays_nothing_for_rocking_or_reversing():
    progress = SectionProgress(0)
    assert [progress.advance(k) for k in (1, 0, 1, 0, 1, 2)] == [1, 0, 0, 0, 0, 1]
    # backwards over the start line and back again: nothing until past the best section
    assert [progress.advance(k) for k in (1, 0, 109, 108, 109, 0, 1, 2, 3)] == [0] * 8 + [1]
    assert progress.best == 3 and progress.laps == 0
    reverse = SectionProgress(50)
    assert sum(reverse.advance((50 - i) % 110) for i in range(1, 200)) == 0
    assert reverse.progress == -199 and reverse.laps == 0
