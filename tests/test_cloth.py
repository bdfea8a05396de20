"""Cloth solver (sdk.solve.cloth) and body transition (sdk.solve.transition).

Small analytic scenes with assertions on penetration, strain, layer order, pins and
invariants, plus one synthetic garment moved between two proxy bodies.
"""
import numpy as np
import pytest
import trimesh

from sdk import metrics
from sdk.errors import InvalidMeshError, OptionsError
from sdk.geometry import closest_point_on_triangles
from sdk.solve.cloth import (ClothOptions, ClothResult, Pins, load_materials, resolve_material,
                             simulate)
from sdk.solve.cloth.collider import SurfaceFrame, SurfaceTopology, project
from sdk.solve.cloth.constraints import dihedral_and_gradients
from tools.synth.scenes import capped_cylinder, grid_sheet, icosphere, tube
from sdk.solve.cloth.topology import bending_stencils, colour_constraints, unique_edges
from sdk.solve.transition import BodySequence, make_transition, slerp_axis_angle, smoothstep

FAST = dict(substeps=10, stretch_iterations=2)


def _strain(x, rest, faces):
    e, _ = unique_edges(faces)
    return metrics.edge_strain(x, rest, e)


# ----------------------------------------------------------------------------- building blocks
def test_dihedral_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(40, 4, 3))
    th, g, ok = dihedral_and_gradients(p)
    assert ok.all()
    num = np.zeros_like(g)
    for a in range(4):
        for c in range(3):
            q = p.copy(); q[:, a, c] += 1e-6
            t1 = dihedral_and_gradients(q)[0]
            q[:, a, c] -= 2e-6
            t2 = dihedral_and_gradients(q)[0]
            num[:, a, c] = (t1 - t2) / 2e-6
    np.testing.assert_allclose(g, num, atol=1e-6)
    flat = np.array([[[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0]]], float)
    assert abs(dihedral_and_gradients(flat)[0][0]) < 1e-12


def test_bending_stencils_non_manifold_every_pair():
    # three faces on one edge (a fin), one duplicate face: 3 pairs on the fin edge, duplicate
    # pairs (same wing) dropped
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [0, 1, 2]])
    st, fp = bending_stencils(faces)
    hinge = np.sort(st[:, :2], axis=1)
    on_fin = np.all(hinge == [0, 1], axis=1)
    wings = {tuple(sorted(w)) for w in st[on_fin, 2:]}
    assert wings == {(2, 3), (2, 4), (3, 4)}
    assert np.all(st[:, 2] != st[:, 3])


def test_colouring_is_conflict_free():
    _, f = grid_sheet(12, 1.0)
    e, _ = unique_edges(f)
    col = colour_constraints(e, 144)
    for c in np.unique(col):
        verts = e[col == c].ravel()
        assert len(verts) == len(np.unique(verts))
    assert col.max() + 1 <= 12


def test_closest_point_and_sign_on_sphere():
    v, f = icosphere(3, 0.3)
    topo = SurfaceTopology(f, v, 0.02)
    fr = SurfaceFrame(topo, v)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(150, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    p = d * rng.uniform(0.2, 0.4, (150, 1))
    cand, _ = fr.candidates(p, 6, 12)
    pr = project(p, cand, topo, fr.vertices, fr.normals)
    tri = v[f]
    P = np.repeat(p, len(f), 0)
    T = np.tile(tri, (len(p), 1, 1))
    cl, _ = closest_point_on_triangles(P, T[:, 0], T[:, 1], T[:, 2])
    brute = np.linalg.norm(P - cl, axis=1).reshape(len(p), -1).min(1)
    np.testing.assert_allclose(np.abs(pr.dist), brute, atol=1e-9)
    inside = metrics.inside_mask(p, v, f)
    assert np.mean((pr.dist < 0) == inside) > 0.995


# ----------------------------------------------------------------------------- scenes
def test_sheet_dropped_on_sphere_comes_to_rest_without_penetrating():
    sv, sf = icosphere(3, 0.25)
    v, f = grid_sheet(25, 0.7, y=0.27)
    body = BodySequence.static(sv, sf, 45)
    r = simulate(v, f, v, body, ClothOptions(**FAST))
    assert np.all(np.isfinite(r.vertices))
    assert r.stats["penetrations"].max() == 0
    assert not metrics.inside_mask(r.vertices, sv, sf).any()
    # draped: the middle rests on the pole, the corners hang well below it
    mid = r.vertices[len(v) // 2]
    assert 0.25 < mid[1] < 0.27
    assert r.vertices[[0, 24, -25, -1], 1].max() < 0.1
    # at rest: the last frames barely move
    assert r.stats["max_speed"][-1] < 0.15
    assert np.mean(np.abs(_strain(r.vertices, v, f))) < 0.03


def test_tube_on_growing_cylinder_keeps_strain_low():
    # a sleeve hanging on a horizontal arm that thickens until the sleeve is nearly tight
    rt = 0.09
    v, f = tube(40, 16, rt, -0.2, 0.2, axis=0, center=(0.0, 0.0))
    v[:, 1] -= rt - 0.05 - 0.006            # loop rests on top of the thin arm
    cv, cf = capped_cylinder(1.0, -0.5, 0.5, 48, 12, axis=0)
    radii = 0.05 + (0.083 - 0.05) * smoothstep(np.linspace(0, 1, 30))
    radii = np.concatenate([radii, np.full(10, radii[-1])])
    frames = np.stack([cv * [1.0, r, r] for r in radii])
    body = BodySequence(frames, cf)
    r = simulate(v, f, v, body, ClothOptions(keep_frames=True))
    strain = np.array([np.mean(np.abs(_strain(x, v, f))) for x in r.frames])
    assert strain.max() <= 0.03, strain.max()
    assert r.stats["penetrations"][-1] == 0
    # the arm really grew into the sleeve: it is now (nearly) round around the arm
    rad = np.linalg.norm(r.vertices[:, 1:], axis=1)
    assert rad.min() > 0.083


def _outside_fraction(x_outer, x_inner, f_inner):
    topo = SurfaceTopology(f_inner, x_inner, 0.01)
    fr = SurfaceFrame(topo, x_inner)
    cand, _ = fr.candidates(x_outer, 6, 12)
    return project(x_outer, cand, topo, fr.vertices, fr.normals).dist


def test_two_layers_are_separated_in_layer_order():
    # inner and outer sleeve on an arm; a band of the outer sleeve starts pushed through the
    # inner one (and its rest shape keeps that dent): layer contact must put it outside
    ri, ro = 0.07, 0.075
    vi, fi = tube(36, 12, ri, -0.15, 0.15, axis=0)
    vo, fo = tube(36, 12, ro, -0.15, 0.15, axis=0)
    vo[:, 1:] *= np.where(np.abs(vo[:, 0]) < 0.05, 0.066 / ro, 1.0)[:, None]
    v = np.concatenate([vi, vo])
    f = np.concatenate([fi, fo + len(vi)])
    layer = np.r_[np.zeros(len(fi), int), np.ones(len(fo), int)]
    cv, cf = capped_cylinder(1.0, -0.4, 0.4, 36, 8, axis=0)
    body = BodySequence.static(cv * [1.0, 0.06, 0.06], cf, 25)
    n = len(vi)
    out = {}
    for sc in ("auto", "off"):
        r = simulate(v, f, v, body, ClothOptions(**FAST, cloth_thickness=0.003, gravity=(0, 0, 0),
                                                 self_collision=sc), face_layer=layer)
        out[sc] = _outside_fraction(r.vertices[n:], r.vertices[:n], fi)
        if sc == "auto":
            assert r.info["cloth_contact"] and r.info["n_layers"] == 2
    assert np.all(out["auto"] > 0.002)                 # outer is outside the inner layer
    assert np.mean(out["off"] < 0) > 0.2               # control: without it they stay crossed


def test_pins_hold_and_follow_targets():
    v, f = grid_sheet(15, 0.5, y=1.0)
    far_v, far_f = icosphere(1, 0.05, (0, -5, 0))
    T = 20
    body = BodySequence.static(far_v, far_f, T)
    corners = np.array([0, 14])
    # hard pins moving along x by 10 cm over the sequence
    tg = np.stack([v[corners] + [0.1 * k / (T - 1), 0, 0] for k in range(T)])
    r = simulate(v, f, v, body, ClothOptions(**FAST, keep_frames=True),
                 pins=Pins(corners, targets=tg))
    np.testing.assert_allclose(r.frames[:, corners], tg, atol=1e-9)
    assert r.vertices[:, 1].min() < 0.8         # the rest fell and hangs from the pins
    # attachment to the body: a waistband riding on a sphere that moves up 10 cm
    sv, sf = icosphere(3, 0.2)
    band = tube(30, 4, 0.205, -0.02, 0.02, axis=1)
    frames = np.stack([sv + [0, 0.1 * k / 19, 0] for k in range(20)])
    rb = simulate(band[0], band[1], band[0], BodySequence(frames, sf),
                  ClothOptions(**FAST, follow_body=0.0), pins=Pins(np.arange(0, 120, 4), attach_to_body=True))
    np.testing.assert_allclose(rb.vertices[::4, 1] - band[0][::4, 1], 0.1, atol=2e-3)


def test_late_soft_pins_and_weightless_frames():
    v, f = grid_sheet(15, 0.5, y=1.0)
    far_v, far_f = icosphere(1, 0.05, (0, -5, 0))
    T = 20
    body = BodySequence.static(far_v, far_f, T)
    corners = np.array([0, 14])
    # weightless first 5 frames: nothing moves; soft pins from frame 10 hold where they are then
    r = simulate(v, f, v, body, ClothOptions(**FAST, keep_frames=True, weightless_frames=5),
                 pins=Pins(corners, attach_to_body=True, compliance=1e-6, start_frame=10))
    np.testing.assert_allclose(r.frames[4], v, atol=1e-9)
    assert r.frames[9][corners, 1].max() < 1.0 - 1e-3            # free (falling) before frame 10
    np.testing.assert_allclose(r.frames[-1][corners], r.frames[10][corners], atol=2e-3)
    assert r.vertices[:, 1].min() < r.frames[10][:, 1].min() - 0.05  # the rest keeps falling
    with pytest.raises(OptionsError, match="start_frame"):
        simulate(v, f, v, body, ClothOptions(**FAST), pins=Pins(corners, start_frame=3))  # hard + late


def test_attached_pins_bind_within_reach_and_rest_at_most_max_offset_off_the_body():
    """A sheet 8 cm above a sphere, its centre an attached lift-only pin: bound with the
    offset capped at 2 cm it falls until it hangs 2 cm over its body point; uncapped it stays
    where it bound; out of reach (5 cm) it is free and falls onto the sphere."""
    sv, sf = icosphere(3, 0.2)
    v, f = grid_sheet(11, 0.2, y=0.28)
    c = np.array([60])
    body = BodySequence.static(sv, sf, 20)
    heights = {}
    for name, reach, cap in (("capped", 0.12, 0.02), ("uncapped", 0.12, np.inf), ("free", 0.05, 0.02)):
        pins = Pins(c, attach_to_body=True, compliance=1e-6, bind_radius=reach, lift_only=True, max_offset=cap)
        heights[name] = simulate(v, f, v, body, ClothOptions(**FAST), pins=pins).vertices[60, 1]
    assert abs(heights["capped"] - 0.22) < 2e-3, heights
    assert abs(heights["uncapped"] - 0.28) < 2e-3, heights
    assert heights["free"] < 0.21, heights
    with pytest.raises(OptionsError, match="max_offset"):
        simulate(v, f, v, body, ClothOptions(**FAST), pins=Pins(c, attach_to_body=True, compliance=1e-6,
                                                                max_offset=-1.0))


def test_waistband_only_for_bottoms():
    from sdk.body import load_default_body
    from sdk.solve.waistband import waistband
    from sdk.stages import garment_correspondence
    from tools.synth.cases import make_garment

    body = load_default_body()
    for kind, expect in (("shorts", True), ("trousers", True), ("shirt", False)):
        g = make_garment(body, 7, kind)
        corr = garment_correspondence(g.vertices, g.faces, body, method="nearest")
        w = waistband(g.vertices, g.faces, corr, body)
        assert (len(w) > 0) == expect, kind
        if expect:   # the top open edge, around the waist
            assert np.ptp(g.vertices[w, 1]) <= 0.03 + 1e-9
            assert g.vertices[w, 1].min() > np.percentile(g.vertices[:, 1], 90)


def test_non_manifold_multi_piece_garment_runs_without_nan():
    sv, sf = icosphere(3, 0.2)
    a, fa = grid_sheet(12, 0.5, y=0.23)
    b, fb = grid_sheet(8, 0.3, y=0.26)          # a second piece above the first
    fin = np.array([[0.0, 0.3, 0.0]])           # a fin: third face on an interior edge
    v = np.concatenate([a, b, fin])
    e0, e1 = fa[40, 0], fa[40, 1]
    extra = np.array([[e0, e1, len(v) - 1], fa[41], [e0, e0, e1]])   # fin, duplicate, degenerate
    f = np.concatenate([fa, fb + len(a), extra])
    body = BodySequence.static(sv, sf, 20)
    r = simulate(v, f, v, body, ClothOptions(**FAST, material="silk"))
    assert np.all(np.isfinite(r.vertices))
    assert r.info["n_pieces"] == 2 and r.info["cloth_contact"]
    for k, arr in r.stats.items():
        assert np.all(np.isfinite(arr)), k
    assert r.stats["penetrations"][-1] == 0


def test_output_keeps_topology_uvs_and_order(tmp_path):
    v, f = grid_sheet(10, 0.4, y=0.5)
    far_v, far_f = icosphere(1, 0.05, (0, -5, 0))
    body = BodySequence.static(far_v, far_f, 3)
    # no forces, no contact: nothing may move, bit for bit the order is kept
    r0 = simulate(v, f, v, body, ClothOptions(**FAST, gravity=(0, 0, 0)))
    np.testing.assert_allclose(r0.vertices, v, atol=1e-12)
    r = simulate(v, f, v, body, ClothOptions(**FAST))
    assert r.vertices.shape == v.shape and np.array_equal(r.faces, f)
    uv = np.random.default_rng(0).random((len(v), 2))
    mesh = trimesh.Trimesh(v, f, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv))
    out = r.with_positions(mesh)
    assert np.array_equal(out.faces, f)
    np.testing.assert_array_equal(out.visual.uv, uv)
    np.testing.assert_allclose(out.vertices, r.vertices)
    p = tmp_path / "cloth.npz"
    r.save(p)
    back = ClothResult.load(p)
    np.testing.assert_array_equal(back.vertices, r.vertices)
    np.testing.assert_array_equal(back.stats["max_speed"], r.stats["max_speed"])
    assert back.info["n_edges"] == r.info["n_edges"]


def test_resize_scales_rest_shape():
    v, f = grid_sheet(8, 0.3, y=0.5)
    far_v, far_f = icosphere(1, 0.05, (0, -5, 0))
    body = BodySequence.static(far_v, far_f, 30)
    opts = ClothOptions(**FAST, gravity=(0, 0, 0), resize=1.1, damping=5.0)
    r = simulate(v, f, v, body, opts)
    assert abs(np.mean(_strain(r.vertices, v, f)) - 0.1) < 0.01
    # automatic: the body sequence's fitted xyz scale s
    rs = simulate(v, f, v, BodySequence(body.vertices, body.faces, scale=[1.2, 1, 1]),
                  ClothOptions(**FAST, gravity=(0, 0, 0), resize="auto", damping=5.0))
    assert rs.info["resize"] == [1.2, 1.0, 1.0]
    s = _strain(rs.vertices, v * [1.2, 1, 1], f)
    assert np.mean(np.abs(s)) < 0.015
    ext = np.ptp(rs.vertices[:, [0, 2]], axis=0) / np.ptp(v[:, [0, 2]], axis=0)
    assert ext[0] > 1.15 and ext[1] < 1.08


def test_rest_triangles_pattern_rest():
    # a sewing-pattern style rest: per-face triangles 10 % smaller than the placed mesh (and
    # flat): the sheet contracts to them; the wrong-size rest_verts are ignored for lengths
    v, f = grid_sheet(8, 0.3, y=0.5)
    body = BodySequence.static(*icosphere(1, 0.05, (0, -5, 0)), 30)
    r = simulate(v, f, v * 3.0, body, ClothOptions(**FAST, gravity=(0, 0, 0), damping=5.0),
                 rest_triangles=(v * 0.9)[f])
    assert abs(np.mean(_strain(r.vertices, v, f)) + 0.1) < 0.01
    assert np.ptp(r.vertices[:, 1]) < 1e-6          # flat rest: it stays flat
    with pytest.raises(InvalidMeshError, match="rest_triangles"):
        simulate(v, f, v, body, ClothOptions(), rest_triangles=v[f][:3])


def test_character_mesh_collider_for_last_frames():
    # proxy: a sphere.  character: another tessellation of it plus a box part sticking 2 cm
    # out at the top (interpenetrating components, some faces duplicated with flipped
    # winding, like concatenated robot links).  The cloth must end outside the character.
    sv, sf = icosphere(3, 0.2)
    cs_v, cs_f = icosphere(2, 0.203)
    box = trimesh.creation.box((0.12, 0.05, 0.12))
    bxv = np.asarray(box.vertices) + [0, 0.2, 0]
    cv = np.concatenate([cs_v, bxv])
    cf = np.concatenate([cs_f, box.faces + len(cs_v), cs_f[:30, ::-1]])
    v, f = grid_sheet(21, 0.7, y=0.205)
    body = BodySequence(np.repeat(sv[None], 30, 0), sf, character_vertices=cv,
                        character_faces=cf, character_frames=12)
    r = simulate(v, f, v, body, ClothOptions(**FAST, keep_frames=True))
    assert r.stats["collider_is_character"][-1] == 1 and r.stats["collider_is_character"][0] == 0
    assert metrics.interpenetration_ratio(r.frames[17], cv, cf) > 0.01   # it started inside
    assert metrics.interpenetration_ratio(r.vertices, cv, cf) == 0.0
    assert r.stats["penetrations"][-1] == 0


def test_cover_encloses_what_stands_out_of_the_proxy():
    """cover_offsets grows a sphere proxy over a box whose corners stand 6.5 cm out of it: every
    box vertex ends inside the grown proxy; a box well inside gets no offset at all; the
    sequence grows in over COVER_FRAMES frames before the switch and stays grown."""
    from sdk.geometry import InsideTester
    from sdk.solve.transition import COVER_FRAMES, COVER_MARGIN, cover_character, cover_offsets

    sv, sf = icosphere(3, 0.1)
    box = trimesh.creation.box((0.19, 0.19, 0.19))
    bv, bf = np.asarray(box.vertices), np.asarray(box.faces)
    d = cover_offsets(sv, sf, bv, bf)
    assert InsideTester.build(sv + d, sf)(bv).all()
    assert np.linalg.norm(d, axis=1).max() < 0.0645 + 4 * COVER_MARGIN
    assert not cover_offsets(sv, sf, 0.3 * bv, bf).any()
    seq = BodySequence(np.repeat(sv[None], 20, 0), sf, character_vertices=bv, character_faces=bf,
                       character_frames=6)
    grown = cover_character(seq).vertices - seq.vertices
    first = 20 - 6 - COVER_FRAMES
    assert not grown[:first].any()
    np.testing.assert_allclose(grown[first], d / COVER_FRAMES)
    np.testing.assert_allclose(grown[14:], np.broadcast_to(d, (6,) + d.shape))
    plain = BodySequence(np.repeat(sv[None], 20, 0), sf)
    assert cover_character(plain) is plain


def test_cover_keeps_the_cloth_out_of_a_part_the_proxy_misses():
    """The scene of test_character_mesh_collider_for_last_frames with the proxy covering the
    box part first: the cloth is no longer inside the character when the collider switches."""
    from sdk.solve.transition import cover_character

    sv, sf = icosphere(3, 0.2)
    cs_v, cs_f = icosphere(2, 0.203)
    box = trimesh.creation.box((0.12, 0.05, 0.12))
    cv = np.concatenate([cs_v, np.asarray(box.vertices) + [0, 0.2, 0]])
    cf = np.concatenate([cs_f, box.faces + len(cs_v), cs_f[:30, ::-1]])
    v, f = grid_sheet(21, 0.7, y=0.205)
    body = cover_character(BodySequence(np.repeat(sv[None], 30, 0), sf, character_vertices=cv,
                                        character_faces=cf, character_frames=12))
    r = simulate(v, f, v, body, ClothOptions(**FAST, keep_frames=True))
    assert metrics.interpenetration_ratio(r.frames[17], cv, cf) < 0.002
    assert metrics.interpenetration_ratio(r.vertices, cv, cf) == 0.0


def test_fast_thin_limb_does_not_tunnel():
    # a 3 cm bar lifts a draped cloth by 40 cm in 6 frames (2 m/s)
    bv, bf = capped_cylinder(0.015, -0.5, 0.5, 16, 8, axis=0)
    v, f = grid_sheet(21, 0.5, y=0.02)
    ys = np.concatenate([np.zeros(10), np.linspace(0, 0.4, 7)[1:], np.full(8, 0.4)])
    body = BodySequence(np.stack([bv + [0, y, 0] for y in ys]), bf)
    for follow in (0.0, 1.0):
        r = simulate(v, f, v, body, ClothOptions(**FAST, follow_body=follow))
        # the bar moves 6.7 cm per frame: those frames are subdivided
        assert r.stats["substeps"][10:16].min() > FAST["substeps"]
        y = r.vertices[:, 1]
        # still hanging on the bar (a tunnelled cloth would be left behind near y = 0)
        assert y.max() > 0.415 and np.median(y) > 0.25
        assert not metrics.inside_mask(r.vertices, bv + [0, 0.4, 0], bf).any()


def test_moving_frames_take_their_own_substep_count_and_motion_still_raises_it():
    # the growing-arm sleeve: transition frames at 4 substeps, the 10 static frames at FAST's
    rt = 0.09
    v, f = tube(40, 16, rt, -0.2, 0.2, axis=0, center=(0.0, 0.0))
    v[:, 1] -= rt - 0.05 - 0.006
    cv, cf = capped_cylinder(1.0, -0.5, 0.5, 48, 12, axis=0)
    radii = 0.05 + (0.083 - 0.05) * smoothstep(np.linspace(0, 1, 12))
    body = BodySequence(np.stack([cv * [1.0, r, r] for r in np.r_[radii, np.full(6, radii[-1])]]), cf)
    r = simulate(v, f, v, body, ClothOptions(**FAST, moving_substeps=4))
    n = r.stats["substeps"]
    assert n[1:11].min() >= 4 and n[1:11].max() < FAST["substeps"], n
    assert (n[12:] == FAST["substeps"]).all(), n
    assert r.stats["penetrations"][-1] == 0
    # a 3 cm bar lifting the cloth 6.7 cm a frame: the motion rule still subdivides those frames
    bv, bf = capped_cylinder(0.015, -0.5, 0.5, 16, 8, axis=0)
    v, f = grid_sheet(21, 0.5, y=0.02)
    ys = np.concatenate([np.zeros(4), np.linspace(0, 0.4, 7)[1:], np.full(4, 0.4)])
    r = simulate(v, f, v, BodySequence(np.stack([bv + [0, y, 0] for y in ys]), bf),
                 ClothOptions(**FAST, moving_substeps=2))
    assert r.stats["substeps"][4:10].min() > 2
    assert np.median(r.vertices[:, 1]) > 0.25


def test_certified_contact_equals_testing_every_candidate():
    # a bar lifting a sheet (body motion, sliding, follow_body): testing the two nearest
    # candidates plus the distance bound must give bit for bit the answer of testing all six
    # candidates every substep, with far fewer full tests
    bv, bf = capped_cylinder(0.015, -0.5, 0.5, 16, 8, axis=0)
    v, f = grid_sheet(21, 0.5, y=0.02)
    ys = np.concatenate([np.zeros(4), np.linspace(0, 0.3, 7)[1:], np.full(3, 0.3)])
    body = BodySequence(np.stack([bv * [1, 1 + y, 1 + y] + [0, y, 0] for y in ys]), bf)
    r = {k: simulate(v, f, v, body, ClothOptions(**FAST, k_near=k)) for k in (2, 6)}
    assert r[2].info["contact_tests"] == r[6].info["contact_tests"] > 0
    assert r[2].info["full_contact_tests"] < 0.3 * r[2].info["contact_tests"]
    np.testing.assert_array_equal(r[2].vertices, r[6].vertices)


# ----------------------------------------------------------------------------- synthetic garment
def test_synthetic_shirt_moves_to_new_proxy_body():
    import sdk.body as sb
    from tools.synth.cases import make_character, make_garment
    body = sb.load_default_body()
    g = make_garment(body, seed=0, kind="shirt")
    ch = make_character(body, seed=1, pose_amount=0.2, beta_std=0.4, scale_range=(0.95, 1.05),
                        stylise="long_arms")
    seq = make_transition(body, g.params, ch.params, 30, 10)
    r = simulate(g.vertices, g.faces, g.vertices, seq, ClothOptions(resize="auto"))
    target = body.forward(**{k: ch.params[k] for k in ("pose", "betas", "transl", "displacement",
                                                        "scale")}).vertices
    np.testing.assert_allclose(seq.vertices[-1], target)
    ip = metrics.interpenetration_ratio(r.vertices, target, body.faces)
    rest = g.vertices * np.asarray(r.info["resize"])
    s = np.abs(_strain(r.vertices, rest, g.faces))
    assert ip <= 0.005, ip
    assert s.mean() <= 0.03, s.mean()


# ----------------------------------------------------------------------------- transition
class _TwoJointTube:
    """A tiny body model with the sdk.body forward contract: a vertical tube whose upper half
    is skinned to joint 1 (rotating about the joint at y = 0.5)."""

    def __init__(self):
        self.v_template, self.faces = tube(12, 11, 0.05, 0.0, 1.0, axis=1)
        self.J, self.B = 2, 1
        self.V = len(self.v_template)
        self.w = (self.v_template[:, 1] > 0.5).astype(float)

    def forward(self, pose, betas, transl, displacement=None, scale=None):
        from scipy.spatial.transform import Rotation
        v = self.v_template * [1 + betas[0], 1, 1 + betas[0]]
        if displacement is not None:
            v = v + displacement
        R0 = Rotation.from_rotvec(pose[0])
        R1 = R0 * Rotation.from_rotvec(pose[1])
        j = np.array([0, 0.5, 0])
        low = R0.apply(v)
        up = R1.apply(v - j) + R0.apply(j)
        out = np.where(self.w[:, None] > 0, up, low) * (1 if scale is None else scale) + transl

        class O:
            vertices = out
        return O()


def test_transition_schedule_and_slerp():
    m = _TwoJointTube()
    start = dict(pose=np.zeros((2, 3)), betas=[0.0], transl=np.zeros(3))
    end = dict(pose=np.array([[0, 0.5, 0], [0, 0, 1.2]]), betas=[0.3], transl=[0.1, 0, 0],
               displacement=np.full((m.V, 3), 0.01), scale=[1.1, 1.0, 0.9])
    seq = make_transition(m, start, end, 30, 10)
    assert seq.n_frames == 40
    np.testing.assert_allclose(seq.vertices[0], m.forward(start["pose"], [0.0], np.zeros(3)).vertices)
    fin = m.forward(end["pose"], [0.3], end["transl"], end["displacement"], np.array(end["scale"])).vertices
    np.testing.assert_allclose(seq.vertices[29], fin, atol=1e-12)
    np.testing.assert_allclose(seq.vertices[-1], fin, atol=1e-12)
    a = seq.alpha
    assert a[0] == 0 and np.all(np.diff(a) >= 0) and np.all(a[29:] == 1)
    assert a[1] < 1.0 / 29 and a[28] > 28.0 / 29          # smoothstep: slow start and end
    np.testing.assert_allclose(seq.scale, [1.1, 1.0, 0.9])
    # slerp: constant angular speed along the shortest arc, per joint
    p0 = np.array([[0, 0, 3.0]])
    p1 = np.array([[0, 0, -3.0]])                         # shortest arc goes through pi
    mid = slerp_axis_angle(p0, p1, 0.5)
    assert abs(abs(mid[0, 2]) - np.pi) < 1e-9
    with pytest.raises(OptionsError, match="end.pose"):
        make_transition(m, start, dict(pose=np.zeros((3, 3))), 30, 10)


def test_body_sequence_save_load(tmp_path):
    sv, sf = icosphere(1, 0.2)
    seq = BodySequence(np.repeat(sv[None], 4, 0), sf, scale=[1, 2, 3],
                       character_vertices=sv * 1.1, character_faces=sf, character_frames=2)
    seq.save(tmp_path / "b.npz")
    back = BodySequence.load(tmp_path / "b.npz")
    assert back.character_frames == 2 and back.uses_character(3) and not back.uses_character(1)
    np.testing.assert_allclose(back.vertices, seq.vertices, atol=1e-6)


# ----------------------------------------------------------------------------- materials & errors
def test_material_presets_and_errors():
    mats = load_materials()
    for name in ("cotton", "denim", "silk", "jersey", "leather", "wool"):
        assert name in mats
    assert mats["denim"].density > mats["silk"].density
    assert mats["silk"].bend_compliance > mats["leather"].bend_compliance
    m = resolve_material({"preset": "denim", "friction_static": 0.9})
    assert m.friction_static == 0.9 and m.density == mats["denim"].density
    with pytest.raises(OptionsError, match="options.material: unknown material 'velvet'"):
        resolve_material("velvet", "options.material")
    with pytest.raises(OptionsError, match="density"):
        resolve_material({"preset": "cotton", "density": -1})
    v, f = grid_sheet(6, 0.2)
    body = BodySequence.static(*icosphere(1, 0.05, (0, -5, 0)), 2)
    with pytest.raises(OptionsError, match="piece_materials"):
        simulate(v, f, v, body, ClothOptions(piece_materials={"7": "silk"}))


def test_piece_material_override_changes_mass():
    a, fa = grid_sheet(6, 0.2, y=0.0)
    b, fb = grid_sheet(6, 0.2, y=0.5)
    v = np.concatenate([a, b])
    f = np.concatenate([fa, fb + len(a)])
    body = BodySequence.static(*icosphere(1, 0.05, (0, -5, 0)), 2)
    mats = load_materials()
    r = simulate(v, f, v, body, ClothOptions(**FAST, material="silk",
                                             piece_materials={1: "leather"}))
    m = np.array(r.info["piece_mass_kg"])
    np.testing.assert_allclose(m, 0.04 * np.array([mats["silk"].density, mats["leather"].density]))
    r2 = simulate(v, f, v, body, ClothOptions(**FAST, material="silk",
                                              piece_materials={"back": "wool"}),
                  face_piece=np.r_[np.zeros(len(fa)), np.ones(len(fb))].astype(int),
                  piece_names=["front", "back"])
    assert r2.info["piece_mass_kg"][1] == pytest.approx(0.04 * mats["wool"].density)


def test_bad_inputs_raise_typed_errors():
    v, f = grid_sheet(5, 0.2)
    body = BodySequence.static(*icosphere(1, 0.05, (0, -5, 0)), 2)
    with pytest.raises(OptionsError, match="options.substeps"):
        simulate(v, f, v, body, ClothOptions(substeps=0))
    with pytest.raises(OptionsError, match="options.method"):
        simulate(v, f, v, body, ClothOptions(method="newton"))
    with pytest.raises(OptionsError, match="options.resize"):
        simulate(v, f, v, body, ClothOptions(resize=-1))
    with pytest.raises(InvalidMeshError, match="garment faces"):
        simulate(v, f + 100, v, body, ClothOptions())
    with pytest.raises(InvalidMeshError, match="garment_verts"):
        simulate(np.full_like(v, np.nan), f, v, body, ClothOptions())
    with pytest.raises(OptionsError, match="pins.indices"):
        simulate(v, f, v, body, ClothOptions(), pins=Pins([999]))
    with pytest.raises(OptionsError, match="unknown field"):
        ClothOptions.from_dict({"substep": 3})


# ----------------------------------------------------------------------------- model / state / step
def test_model_state_step_equals_simulate_and_reports_every_frame():
    from sdk.solve.cloth import build_model, finish, init_state, step_frame
    sv, sf = icosphere(3, 0.25)
    v, f = grid_sheet(15, 0.6, y=0.27)
    seq = BodySequence(np.stack([sv + [0, 0.004 * k, 0] for k in range(6)]), sf)
    opts = ClothOptions(**FAST)
    pins = Pins(np.array([0, 14]), compliance=1e-4, attach_to_body=True)
    calls = []
    ref = simulate(v, f, v, seq, opts, pins=pins, progress=lambda k, n: calls.append((k, n)))
    assert calls == [(k, 6) for k in range(1, 7)]
    model = build_model(v, f, v, seq, opts, pins=pins)
    state = init_state(model)
    for k in range(6):
        assert step_frame(model, state).frame == k + 1
    res = finish(model, state)
    np.testing.assert_array_equal(res.vertices, ref.vertices)
    np.testing.assert_array_equal(res.stats["substeps"], ref.stats["substeps"])
    assert res.info["cache_key"] == ref.info["cache_key"]


def test_settled_static_frames_stop_early_with_the_same_drape():
    # a small sheet landing on a nearly flat, large dome: at rest within a few frames
    sv, sf = icosphere(4, 2.0, (0, -2.0, 0))
    v, f = grid_sheet(15, 0.3, y=0.006)
    body = BodySequence.static(sv, sf, 20)
    full = simulate(v, f, v, body, ClothOptions(**FAST))
    fast = simulate(v, f, v, body, ClothOptions(**FAST, settle_speed=0.01))
    assert fast.stats["substeps"][0] == 10                    # still falling: every substep
    assert fast.stats["substeps"][-10:].max() == 4            # settled: the minimum only
    assert fast.info["settled_substeps_skipped"] > 0.4 * full.stats["substeps"].sum()
    assert fast.stats["penetrations"].max() == 0
    assert np.abs(fast.vertices - full.vertices).max() < 1e-3
    assert abs(fast.stats["mean_abs_strain"][-1] - full.stats["mean_abs_strain"][-1]) < 1e-3
    # a moving body never settles early
    seq = BodySequence(np.stack([sv + [0, 0.002 * k, 0] for k in range(5)]), sf)
    r = simulate(v, f, v, seq, ClothOptions(**FAST, settle_speed=10.0))
    assert r.stats["substeps"][1:].min() >= 10


def test_shipped_materials_match_their_schema(tmp_path):
    # loading the shipped presets skips the schema check (import time); it holds here
    import json
    from sdk.solve.cloth.materials import MATERIALS_PATH, _validate
    doc = json.loads(MATERIALS_PATH.read_text())
    _validate(doc, "shipped materials")
    # a user file is still checked
    bad = dict(doc, materials={"x": dict(doc["materials"]["cotton"], density="heavy")})
    p = tmp_path / "mats.json"
    p.write_text(json.dumps(bad))
    with pytest.raises(OptionsError, match="density"):
        load_materials(p)


def test_attached_pins_bind_only_within_their_radius():
    """Shoulder bands (issue 11): attached pins farther than bind_radius from the body when they
    bind stay free; the near ones ride on it."""
    sv, sf = icosphere(3, 0.2)
    near = tube(30, 4, 0.205, -0.02, 0.02, axis=1)
    far = tube(30, 4, 0.30, -0.02, 0.02, axis=1)
    v = np.concatenate([near[0], far[0]])
    f = np.concatenate([near[1], far[1] + len(near[0])])
    frames = np.stack([sv + [0, 0.1 * k / 19, 0] for k in range(20)])
    pins = Pins(np.arange(len(v)), attach_to_body=True, compliance=1e-6, bind_radius=0.02)
    r = simulate(v, f, v, BodySequence(frames, sf), ClothOptions(**FAST, follow_body=0.0), pins=pins)
    n = len(near[0])
    np.testing.assert_allclose(r.vertices[:n, 1] - v[:n, 1], 0.1, atol=2e-3)
    assert np.all(r.vertices[n:, 1] < v[n:, 1] - 0.05)       # free: it fell
    with pytest.raises(OptionsError, match="bind_radius"):
        simulate(v, f, v, BodySequence(frames, sf), ClothOptions(**FAST),
                 pins=Pins(np.arange(4), attach_to_body=True, compliance=1e-6, bind_radius=np.ones(3)))


def test_rigid_alignment_moves_the_start_body_rigidly():
    """The transition's rigid part (root rotation, pelvis position) is applied to the start body
    and the garment before the solver runs (issue 11): the aligned start body is the start body
    moved by that map, with its pelvis where the end body has it."""
    from sdk.body import load_default_body
    from sdk.solve.transition import rigid_alignment

    body = load_default_body()
    rng = np.random.default_rng(3)
    p0 = rng.normal(0, 0.1, (body.J, 3))
    p1 = rng.normal(0, 0.1, (body.J, 3))
    p1[0] = [0, 0.5, 0]                                   # turned 29 degrees about y
    start = dict(pose=p0, betas=rng.normal(0, 0.5, body.B), transl=np.zeros(3))
    end = dict(pose=p1, betas=rng.normal(0, 0.5, body.B), transl=np.array([0.1, 0.9, -0.2]),
               scale=np.full(3, 1.05))
    aligned, align = rigid_alignment(body, start, end)
    v0 = body.forward(start["pose"], start["betas"], start["transl"]).vertices
    out = body.forward(aligned["pose"], aligned["betas"], aligned["transl"])
    np.testing.assert_allclose(out.vertices, align.apply(v0), atol=1e-9)
    np.testing.assert_allclose(out.joints[0], body.forward(p1, end["betas"], end["transl"], None, end["scale"]).joints[0],
                               atol=1e-9)
    np.testing.assert_allclose(align.R @ align.R.T, np.eye(3), atol=1e-12)


def test_lift_only_pins_pull_up_never_sideways():
    """A lift-only pin (shoulder bands, issue 11) holds a hanging sheet up like a pin, but a pin
    whose target moves sideways does not drag the cloth along."""
    v, f = grid_sheet(9, 0.2, y=1.0)
    far_v, far_f = icosphere(1, 0.05, (0, -5, 0))
    T = 15
    body = BodySequence.static(far_v, far_f, T)
    top = np.nonzero(v[:, 2] == v[:, 2].min())[0]
    side = np.stack([v[top] + [0.1 * k / (T - 1), 0, 0] for k in range(T)])
    hold = simulate(v, f, v, body, ClothOptions(**FAST), pins=Pins(top, targets=side, compliance=1e-6, lift_only=True))
    free = simulate(v, f, v, body, ClothOptions(**FAST))
    assert hold.vertices[top, 1].min() > 1.0 - 2e-3 > free.vertices[top, 1].max()   # held up
    assert np.abs(hold.vertices[top, 0] - v[top, 0]).max() < 0.02                      # not dragged 10 cm
