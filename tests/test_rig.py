import numpy as np
import trimesh

from sdk.rig import dense_weights, top_k, transfer_weights


def _limb():
    """A vertical capsule 'limb' skinned to two joints by height (lower half -> 0, upper -> 1)."""
    body = trimesh.creation.capsule(height=1.0, radius=0.1, count=[24, 24])
    w1 = np.clip((body.vertices[:, 2] + 0.1) / 0.2, 0, 1)  # blend band around z=0
    W = np.stack([1 - w1, w1], 1)
    return body, W


def test_transfer_copies_close_vertices_and_inpaints_far_ones():
    body, W = _limb()
    sleeve = trimesh.creation.cylinder(radius=0.12, height=1.0, sections=32)
    sleeve = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(sleeve.vertices, sleeve.faces, 0.05))
    V = sleeve.vertices.copy()
    # flare the top rim far away from the body: those vertices must be inpainted
    top = V[:, 2] > 0.45
    V[top, :2] *= 4.0
    skin = transfer_weights(V, sleeve.faces, body.vertices, body.faces,
                            dense_weights(np.array([[0, 1]] * len(W)), W, 2), ["lower", "upper"],
                            source="character", max_distance=0.05)
    assert skin.reliable[~top].mean() > 0.9 and not skin.reliable[top].any()
    np.testing.assert_allclose(skin.weights.sum(1), 1.0, atol=1e-9)
    dom = skin.joints[np.arange(len(V)), np.argmax(skin.weights, 1)]
    low, high = V[:, 2] < -0.2, V[:, 2] > 0.2
    assert (dom[low] == 0).mean() > 0.99 and (dom[high] == 1).mean() > 0.99
    # inpainted rim weights continue the upper joint smoothly (no garbage joints, no NaN)
    assert np.isfinite(skin.weights).all() and (dom[top] == 1).all()


def test_top_k_renormalises():
    W = np.array([[0.1, 0.2, 0.3, 0.15, 0.25], [0, 0, 0, 0, 0.0]])
    j, w = top_k(W, 4)
    np.testing.assert_allclose(w.sum(1), 1)
    assert set(j[0]) == {1, 2, 3, 4}
