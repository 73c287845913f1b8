"""BVH against brute force on random triangle soups: closest hit, any hit, all hits sorted."""

import numpy as np
import pytest

from renderer.kernels import bvh as B
from renderer.kernels import packet as P
from renderer.kernels.jit import jit


def soup(rng, n_tris, size=0.1, clustered=False):
    centres = rng.random((n_tris, 3))
    if clustered:  # dense clumps and long thin triangles stress the SAH splits
        centres = np.concatenate([centres[: n_tris // 2] * 0.05 + 0.5, centres[n_tris // 2:]])
    corners = centres[:, None, :] + rng.normal(0, size, (n_tris, 3, 3))
    positions = corners.reshape(-1, 3)
    triangles = np.arange(3 * n_tris, dtype=np.int32).reshape(n_tris, 3)
    return positions, triangles


def brute_force(positions, triangles, o, d, t_min, t_max):
    """Every (t, tri) hit of the ray with a plain double-precision Moller-Trumbore, sorted."""
    p0 = positions[triangles[:, 0]]
    e1 = positions[triangles[:, 1]] - p0
    e2 = positions[triangles[:, 2]] - p0
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        s = o - p0
        b1 = np.einsum("ij,ij->i", s, p) * inv
        q = np.cross(s, e1)
        b2 = (q @ d) * inv
        t = np.einsum("ij,ij->i", e2, q) * inv
    hit = (det != 0) & (b1 >= 0) & (b1 <= 1) & (b2 >= 0) & (b1 + b2 <= 1) & (t > t_min) & (t < t_max)
    idx = np.flatnonzero(hit)
    order = np.argsort(t[idx])
    return t[idx][order], idx[order]


@jit
def _closest_many(bvh, origins, dirs, t_max):
    n = origins.shape[0]
    tri = np.empty(n, dtype=np.int64)
    t = np.empty(n)
    stack = B.new_stack()
    for i in range(n):
        o = (origins[i, 0], origins[i, 1], origins[i, 2])
        d = (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        tri[i], t[i], _, _ = B.closest_hit(bvh, o, d, 0.0, t_max[i], stack)
    return tri, t


@jit
def _any_many(bvh, origins, dirs, t_max):
    n = origins.shape[0]
    out = np.empty(n, dtype=np.bool_)
    stack = B.new_stack()
    for i in range(n):
        o = (origins[i, 0], origins[i, 1], origins[i, 2])
        d = (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        out[i] = B.any_hit(bvh, o, d, 0.0, t_max[i], stack)
    return out


@jit
def _all(bvh, o, d, t_min, t_max, capacity):
    out_t = np.empty(capacity)
    out_tri = np.empty(capacity, dtype=np.int32)
    b1 = np.empty(capacity)
    b2 = np.empty(capacity)
    n = B.all_hits(bvh, (o[0], o[1], o[2]), (d[0], d[1], d[2]), t_min, t_max, B.new_stack(), out_t, out_tri, b1, b2)
    return n, out_t, out_tri, b1, b2


def rays(rng, n, positions=None, triangles=None):
    """Random rays; with a mesh given, half of them aim at random triangles' centroids."""
    origins = rng.random((n, 3)) * 1.6 - 0.3
    dirs = rng.normal(size=(n, 3))
    if positions is not None:
        aim = rng.integers(0, len(triangles), n // 2)
        dirs[: n // 2] = positions[triangles[aim]].mean(axis=1) - origins[: n // 2]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return origins, dirs


@pytest.mark.parametrize("n_tris,clustered", [(1, False), (7, False), (300, False), (3000, True)])
def test_closest_and_any_hit_match_brute_force(n_tris, clustered):
    rng = np.random.default_rng(n_tris)
    positions, triangles = soup(rng, n_tris, clustered=clustered)
    bvh = B.build_bvh(positions, triangles)
    assert sorted(bvh.tri_index) == list(range(n_tris))
    origins, dirs = rays(rng, 2000, positions, triangles)
    t_max = np.where(rng.random(2000) < 0.5, np.inf, rng.random(2000))
    tri, t = _closest_many(bvh, origins, dirs, t_max)
    blocked = _any_many(bvh, origins, dirs, t_max)
    n_hits = 0
    for i in range(len(origins)):
        ts, idx = brute_force(positions, triangles, origins[i], dirs[i], 0.0, t_max[i])
        if len(ts) == 0:
            assert tri[i] == -1 and t[i] == np.inf and not blocked[i]
        else:
            n_hits += 1
            assert t[i] == pytest.approx(ts[0], rel=1e-12)
            assert tri[i] == idx[0] or ts[1] == pytest.approx(ts[0], rel=1e-12)  # ties: either triangle
            assert blocked[i]
    assert n_hits > 400



@jit
def _closest_and_scalar_test(bvh, slot_of, origins, dirs):
    """Per ray: the closest hit's (t, b1, b2), and the scalar triangle test's on the triangle it names."""
    n = origins.shape[0]
    out = np.full((n, 6), np.nan)
    stack = B.new_stack()
    for i in range(n):
        o = (origins[i, 0], origins[i, 1], origins[i, 2])
        d = (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        tri, t, b1, b2 = B.closest_hit(bvh, o, d, 0.0, np.inf, stack)
        if tri >= 0:
            t_s, b1_s, b2_s = B._hit_triangle(bvh.tri_vertex, slot_of[tri], o, d, 0.0, np.inf)
            out[i] = t, b1, b2, t_s, b1_s, b2_s
    return out


def test_vector_leaf_tests_compute_the_scalar_tests_bits():
    # the <8 x double> leaf test must do the scalar Moller-Trumbore's arithmetic in its order
    # (no fused multiply-add, no reassociation): the same t and barycentrics to the last bit
    rng = np.random.default_rng(5)
    positions, triangles = soup(rng, 500, clustered=True)
    bvh = B.build_bvh(positions, triangles)
    slot_of = np.argsort(bvh.tri_index).astype(np.int64)
    origins, dirs = rays(rng, 3000, positions, triangles)
    out = _closest_and_scalar_test(bvh, slot_of, origins, dirs)
    hit = ~np.isnan(out[:, 0])
    assert hit.sum() > 1000
    assert np.array_equal(out[hit, :3], out[hit, 3:])

@jit
def _load_packet(packet, origins, dirs, t_max, first, n_lanes):
    """Rays ``first ..`` into the packet's first ``n_lanes`` lanes (fewer at the end); the other lanes empty."""
    for k in range(P.LANES):
        i = first + k
        if k < n_lanes and i < origins.shape[0]:
            P.set_ray(packet, k, (origins[i, 0], origins[i, 1], origins[i, 2]),
                      (dirs[i, 0], dirs[i, 1], dirs[i, 2]), t_max[i])
        else:
            P.clear_lane(packet, k)


@jit
def _packet_many(bvh, origins, dirs, t_max, n_lanes):
    """Closest hits of consecutive rays in packets of ``n_lanes`` (<= LANES) lanes."""
    n = origins.shape[0]
    tri = np.full(n, -1, dtype=np.int64)
    t = np.full(n, np.inf)
    b1 = np.zeros(n)
    b2 = np.zeros(n)
    stack = B.new_stack()
    packet = P.new_packet()
    for first in range(0, n, n_lanes):
        _load_packet(packet, origins, dirs, t_max, first, n_lanes)
        P.packet_closest_hit(bvh, packet, stack)
        for k in range(min(n_lanes, n - first)):
            j = packet.best_j[k]
            if j >= 0:
                i = first + k
                tri[i], t[i], b1[i], b2[i] = bvh.tri_index[j], packet.best_t[k], packet.best_b1[k], packet.best_b2[k]
    return tri, t, b1, b2


@jit
def _closest_many_full(bvh, origins, dirs, t_max):
    n = origins.shape[0]
    out = np.empty((n, 4))
    stack = B.new_stack()
    for i in range(n):
        o = (origins[i, 0], origins[i, 1], origins[i, 2])
        d = (dirs[i, 0], dirs[i, 1], dirs[i, 2])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = B.closest_hit(bvh, o, d, 0.0, t_max[i], stack)
    return out


@pytest.mark.parametrize("n_tris,clustered", [(1, False), (7, False), (300, False), (3000, True)])
@pytest.mark.parametrize("n_lanes", [1, 3, 4])
def test_packet_closest_hit_matches_single_rays_and_brute_force(n_tris, clustered, n_lanes):
    """Each lane of a packet finds the single-ray hit (same t and barycentrics), whatever its companions."""
    rng = np.random.default_rng(n_tris + 17)
    positions, triangles = soup(rng, n_tris, clustered=clustered)
    bvh = B.build_bvh(positions, triangles)
    origins, dirs = rays(rng, 2000, positions, triangles)
    t_max = np.where(rng.random(2000) < 0.5, np.inf, rng.random(2000))
    tri, t, b1, b2 = _packet_many(bvh, origins, dirs, t_max, n_lanes)
    single = _closest_many_full(bvh, origins, dirs, t_max)
    hit = single[:, 0] >= 0
    assert hit.sum() > 400 or n_tris < 300
    assert np.array_equal(tri >= 0, hit)
    assert np.array_equal(t, single[:, 1])
    same = tri == single[:, 0]
    assert np.array_equal(b1[same], single[same, 2]) and np.array_equal(b2[same], single[same, 3])
    for i in np.flatnonzero(~same):  # only at a tie: another triangle at the very same distance
        ts, idx = brute_force(positions, triangles, origins[i], dirs[i], 0.0, t_max[i])
        assert tri[i] in idx[ts == ts[0]]
    for i in range(0, 2000, 50):
        ts, idx = brute_force(positions, triangles, origins[i], dirs[i], 0.0, t_max[i])
        assert (len(ts) == 0) == (tri[i] < 0)
        if len(ts):
            assert t[i] == pytest.approx(ts[0], rel=1e-12)


@jit
def _packet_any_many(bvh, origins, dirs, t_max, n_lanes):
    """Whether consecutive rays, in packets of ``n_lanes`` (<= LANES) lanes, hit anything."""
    n = origins.shape[0]
    blocked = np.zeros(n, dtype=np.bool_)
    stack = B.new_stack()
    packet = P.new_packet()
    for first in range(0, n, n_lanes):
        _load_packet(packet, origins, dirs, t_max, first, n_lanes)
        P.packet_any_hit(bvh, packet, stack)
        for k in range(min(n_lanes, n - first)):
            blocked[first + k] = packet.best_j[k] >= 0
    return blocked


@pytest.mark.parametrize("n_tris,clustered", [(1, False), (7, False), (300, False), (3000, True)])
@pytest.mark.parametrize("n_lanes", [1, 3, 4])
def test_packet_any_hit_matches_single_shadow_rays(n_tris, clustered, n_lanes):
    """Each lane of a shadow packet is blocked exactly when ``any_hit`` says its ray is."""
    rng = np.random.default_rng(n_tris + 29)
    positions, triangles = soup(rng, n_tris, clustered=clustered)
    bvh = B.build_bvh(positions, triangles)
    origins, dirs = rays(rng, 2000, positions, triangles)
    t_max = np.where(rng.random(2000) < 0.2, np.inf, 2.0 * rng.random(2000))
    blocked = _packet_any_many(bvh, origins, dirs, t_max, n_lanes)
    single = _any_many(bvh, origins, dirs, t_max)
    assert np.array_equal(blocked, single)
    assert 0 < single.sum() < 2000 or n_tris < 300  # both answers occur


def test_all_hits_are_every_crossing_sorted():
    rng = np.random.default_rng(5)
    positions, triangles = soup(rng, 2000, size=0.2, clustered=True)
    bvh = B.build_bvh(positions, triangles)
    origins, dirs = rays(rng, 300, positions, triangles)
    total = 0
    for i in range(len(origins)):
        ts, idx = brute_force(positions, triangles, origins[i], dirs[i], 0.05, 5.0)
        n, out_t, out_tri, b1, b2 = _all(bvh, origins[i], dirs[i], 0.05, 5.0, 4096)
        assert n == len(ts)
        np.testing.assert_allclose(out_t[:n], ts, rtol=1e-12)
        assert set(out_tri[:n]) == set(idx)
        assert (np.diff(out_t[:n]) >= 0).all()
        # the barycentrics reproduce the hit point
        for k in range(n):
            p = positions[triangles[out_tri[k]]]
            point = (1 - b1[k] - b2[k]) * p[0] + b1[k] * p[1] + b2[k] * p[2]
            np.testing.assert_allclose(point, origins[i] + out_t[k] * dirs[i], atol=1e-10)
        total += n
    assert total > 1000


def test_all_hits_reports_overflow():
    rng = np.random.default_rng(6)
    positions, triangles = soup(rng, 500, size=0.3)
    bvh = B.build_bvh(positions, triangles)
    o, d = np.array([-1.0, 0.5, 0.5]), np.array([1.0, 0.0, 0.0])
    n_full, t_full, *_ = _all(bvh, o, d, 0.0, np.inf, 1024)
    assert n_full > 8
    n_small, t_small, *_ = _all(bvh, o, d, 0.0, np.inf, 4)
    assert n_small == n_full  # the caller learns the size it needs


def _lanes(bvh, node):
    """(lower corner, upper corner, reference) of each used lane of a wide node."""
    box = bvh.nodes[node]
    for lane in range(4):
        lo = box[[lane, 4 + lane, 8 + lane]]
        hi = box[[12 + lane, 16 + lane, 20 + lane]]
        if np.isfinite(lo).all():
            yield lo, hi, int(bvh.children[node, B.NODE_REFS + lane])


def test_sah_build_is_a_proper_four_wide_hierarchy():
    rng = np.random.default_rng(7)
    positions, triangles = soup(rng, 5000, clustered=True)
    bvh = B.build_bvh(positions, triangles)
    corners = positions[triangles[bvh.tri_index]]  # [T, 3, 3] in BVH order
    covered = np.zeros(5000, dtype=np.int64)
    leaf_sizes, lane_counts, parents = [], [], np.zeros(len(bvh.nodes), dtype=np.int64)
    for node in range(len(bvh.nodes)):
        lanes = list(_lanes(bvh, node))
        lane_counts.append(len(lanes))
        for lo, hi, ref in lanes:
            assert (lo <= hi).all()
            if ref >= 0:  # interior child: its lanes lie inside this lane's box
                parents[ref] += 1
                for child_lo, child_hi, _ in _lanes(bvh, ref):
                    assert (child_lo >= lo).all() and (child_hi <= hi).all()
            else:  # leaf: the box holds its triangles
                first, count = (~ref) >> 4, (~ref) & 15
                assert 1 <= count <= B.MAX_LEAF_SIZE
                covered[first:first + count] += 1
                leaf_sizes.append(count)
                assert (corners[first:first + count] >= lo).all() and (corners[first:first + count] <= hi).all()
    assert (covered == 1).all()  # every triangle slot in exactly one leaf
    assert parents[0] == 0 and (parents[1:] == 1).all()  # a tree: every other node has one parent
    assert np.mean(lane_counts) > 3.0  # nodes are mostly full
    assert np.mean(leaf_sizes) > 1.2  # SAH keeps cheap leaves of several triangles


def test_bad_meshes_are_rejected_with_a_message():
    with pytest.raises(ValueError, match="positions"):
        B.build_bvh(np.zeros((3, 2)), np.zeros((1, 3), dtype=np.int32))
    with pytest.raises(ValueError, match="triangles"):
        B.build_bvh(np.zeros((3, 3)), np.zeros((0, 3), dtype=np.int32))
    with pytest.raises(ValueError, match="out of range"):
        B.build_bvh(np.zeros((3, 3)), np.array([[0, 1, 3]], dtype=np.int32))


def test_a_mesh_beyond_the_int32_leaf_references_is_rejected(monkeypatch):
    monkeypatch.setattr(B, "_MAX_TRIANGLES", 2)  # the real bound, 2**27 triangles, is too big to build here
    with pytest.raises(ValueError, match="at most 1 triangles fit .* got 2"):
        B.build_bvh(np.eye(3), np.array([[0, 1, 2], [2, 1, 0]], dtype=np.int32))


def test_node_rows_are_cache_line_aligned_with_the_references_inside():
    rng = np.random.default_rng(8)
    positions, triangles = soup(rng, 300)
    bvh = B.build_bvh(positions, triangles)
    assert bvh.nodes.dtype == np.float32 and bvh.nodes.shape[1] == B.NODE_ROW
    assert bvh.nodes.ctypes.data % 64 == 0 and bvh.nodes.strides[0] == 128
    assert np.shares_memory(bvh.nodes, bvh.children)  # the references are read from the same rows
    refs = bvh.children[:, B.NODE_REFS:B.NODE_REFS + 4]
    leaves = refs[refs < 0]
    assert (refs[refs >= 0] < len(bvh.nodes)).all() and ((~leaves) & ((1 << B.COUNT_BITS) - 1)).max() <= B.MAX_LEAF_SIZE
