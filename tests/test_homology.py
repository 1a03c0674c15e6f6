"""Cohomology labels of closed surfaces and GF(2) spans (jaxskel.homology)."""

from __future__ import annotations

import numpy as np
import trimesh

from jaxskel.homology import Span, surface_cocycles


def _face_sums(c, faces):
    f = np.asarray(faces)
    return (c.of_edges(f[:, 0], f[:, 1]) ^ c.of_edges(f[:, 1], f[:, 2])
            ^ c.of_edges(f[:, 2], f[:, 0]))


def _loop_class(c, loop):
    loop = np.asarray(loop)
    total = np.zeros(c.labels.shape[1], dtype=np.uint64)
    for a, b in zip(loop, np.roll(loop, -1), strict=True):
        total ^= c.of_edges(np.array([a]), np.array([b]))[0]
    return total


def test_labels_are_cocycles_with_twice_the_genus_of_classes():
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    cases = {
        "sphere": (trimesh.creation.icosphere(subdivisions=2), 0),
        "torus": (torus, 2),
        "two tori": (trimesh.util.concatenate([torus, torus.copy().apply_translation([4, 0, 0])]),
                     4),
    }
    for name, (mesh, rank) in cases.items():
        c = surface_cocycles(len(mesh.vertices), mesh.faces)
        assert c.rank == rank, name
        assert not _face_sums(c, mesh.faces).any(), name  # the labels sum to 0 round every face
        span = Span(c.labels.shape[1])
        assert span.add(c.labels) == rank, name  # the labels carry every basis class


def test_a_meridian_and_a_longitude_of_a_torus_carry_independent_classes():
    # trimesh's torus: vertex (i, j) = i * minor + j, i around the core, j around the tube.
    major, minor = 24, 12
    mesh = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3, major_sections=major,
                                  minor_sections=minor)
    c = surface_cocycles(len(mesh.vertices), mesh.faces)
    index = np.arange(major * minor).reshape(major, minor)
    meridian, longitude = index[0, :], index[:, 0]
    # Check that the rings are loops of the mesh's edges before trusting them as such.
    for ring in (meridian, longitude):
        assert _loop_class(c, ring).shape == (1,)
        keys = set(map(tuple, np.sort(np.asarray(mesh.edges_unique), axis=1).tolist()))
        assert all(tuple(sorted((a, b))) in keys
                   for a, b in zip(ring, np.roll(ring, -1), strict=True))
    m, lon = _loop_class(c, meridian), _loop_class(c, longitude)
    assert m.any() and lon.any() and not np.array_equal(m, lon)
    # A loop round a single face, or any loop that bounds, has class 0.
    assert not _loop_class(c, mesh.faces[0]).any()
    span = Span(1)
    assert span.add(np.stack([m, lon, m ^ lon])) == 2
    assert not span.reduce((m ^ lon)[None]).any()


def test_an_open_surface_has_no_labels():
    open_cylinder = trimesh.creation.cylinder(radius=1.0, height=2.0)
    faces = open_cylinder.faces[: len(open_cylinder.faces) // 2]
    assert surface_cocycles(len(open_cylinder.vertices), faces) is None
    assert surface_cocycles(3, np.zeros((0, 3), dtype=np.int64)) is None


def test_span_reduces_onto_its_rows():
    span = Span(2)
    one = np.array([[1, 0]], dtype=np.uint64)
    high = np.array([[0, 1 << 63]], dtype=np.uint64)
    assert span.add(np.concatenate([one, one, high])) == 2 and span.rank == 2
    assert not span.reduce(one ^ high).any()
    assert span.reduce(np.array([[2, 0]], dtype=np.uint64)).any()
