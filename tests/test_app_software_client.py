"""A browser that draws WebGL in software gets the light scene (issue #20, frame gaps without a
GPU): on a real viser server with a real websocket client, what the server sends after
SceneView.use_software_lighting() is the light Panda (app.view.robot_mesh: every link's visual
decimated to one mesh with far fewer triangles, under the same body frames, at the same poses),
two lights without shadows; a GPU client's scene is the full visual meshes, unchanged. The
decimation itself: a closed surface stays closed-ish and close to the original, colours and
winding are kept, creases keep their own normals."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest

from app.view.robot_mesh import (CREASE_DEG, SOFTWARE_CELL_M, Part, cluster_decimate, crease_normals,
                            glb_parts, glb_triangles, light_glb)
from app.view.flags import OverlayFlags
from app.view.robot_visuals import light_panda_visuals, panda_visuals
from app.view.scene import SOFTWARE_LIGHTS, SceneView
from app.session.trial_engine import TrialEngine
from app.session.input import LeasedCommand
from tests.test_app_scene_pose import viser_client  # noqa: F401  (fixture: real server + client)

LEASE = LeasedCommand(u=(0.0, 0.0), grasp=False, live=True, reason="live", seq=0,
                      t_client=0.0, expired_at=None)


def _engine_snap():
    engine = TrialEngine("IAGF-SA", policy="analytic", seed=0)
    return engine, engine.observe(method=engine.method, lease=LEASE)


def _glbs(messages, timeout: float = 10.0, *, want: int) -> dict[str, bytes]:
    """GLB payloads the client received, by node name (the last one per name), once ``want``
    names have arrived."""
    deadline = time.monotonic() + timeout
    got: dict[str, bytes] = {}
    while time.monotonic() < deadline:
        got = {}
        for m in list(messages):
            if m.get("type") == "GlbMessage":
                data = (m.get("props") or {}).get("glb_data")
                if isinstance(data, (bytes, bytearray)):
                    got[m["name"]] = bytes(data)
        if len(got) >= want:
            return got
        time.sleep(0.05)
    return got


def _removed(messages) -> set[str]:
    return {m["name"] for m in list(messages) if m.get("type") == "RemoveSceneNodeMessage"}


def test_the_software_client_is_sent_the_light_panda_and_a_gpu_client_the_full_one(viser_client):  # noqa: F811
    client, messages = viser_client
    engine, snap = _engine_snap()
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(snap)
    full = panda_visuals()
    links = [v.link for v in full if v.link in snap.body_names]
    assert len(links) == 11  # link0..7, hand, two fingers
    # a GPU client: the full visual meshes, as before, under the body frames
    sent = _glbs(messages, want=len(links))
    gpu_names = {f"/world/{v.link}/visual{i}" for i, v in enumerate(full) if v.link in links}
    assert gpu_names <= set(sent)
    for i, v in enumerate(full):
        if v.link in links:
            assert sent[f"/world/{v.link}/visual{i}"] == v.glb
            assert glb_triangles(v.glb) == v.triangles
    assert not scene.software_lighting
    full_tris = scene.describe()["arm_triangles"]
    assert set(full_tris) == set(links)
    assert sum(full_tris.values()) > 100_000

    # the page says it draws in software: the light scene
    assert scene.use_software_lighting() is True
    assert scene.use_software_lighting() is True  # idempotent: nothing sent twice
    light = {v.link: v for v in light_panda_visuals()}
    d = scene.describe()
    assert d["arm_triangles"] == {k: light[k].triangles for k in links}
    for link in links:  # every link far lighter than its full mesh, none empty
        assert 0 < d["arm_triangles"][link] < 0.4 * full_tris[link], link
    assert sum(d["arm_triangles"].values()) < 0.25 * sum(full_tris.values())
    assert d["bodies"] == sorted(k for k in snap.body_names)  # the same body frames
    sent = _glbs(messages, want=2 * len(links))
    light_names = {f"/world/{v.link}/light{i}" for i, v in enumerate(light_panda_visuals())
                   if v.link in links}
    assert light_names <= set(sent)
    for i, v in enumerate(light_panda_visuals()):
        if v.link in links:
            data = sent[f"/world/{v.link}/light{i}"]
            assert glb_triangles(data) == v.triangles  # what the browser gets is the light mesh
    deadline = time.monotonic() + 5
    while not gpu_names <= _removed(messages) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert gpu_names <= _removed(messages)  # the full meshes are gone from its scene
    # same poses: each light node sits at its visual's offset in the link frame
    for link, _, h in scene._visuals:
        v = light[link]
        np.testing.assert_allclose(h.position, v.position, atol=1e-12)
        np.testing.assert_allclose(h.wxyz, v.wxyz, atol=1e-12)
    # the lights: two, no shadows, no environment map
    assert scene._key_light.intensity == SOFTWARE_LIGHTS[0]
    assert scene._hemisphere.intensity == SOFTWARE_LIGHTS[1]
    assert scene._key_light.cast_shadow is False
    env = [m for m in list(messages) if m.get("type") == "EnableLightsMessage"]
    assert env and env[-1].get("enabled") is False

    # the bodies still move: an update sets the frames the light meshes hang from
    engine.command(np.array([0.15, 0.05]), False)
    for _ in range(400):
        engine.tick()
    snap2 = engine.observe(method=engine.method, lease=LEASE)
    scene.update(snap2)
    i7 = snap2.body_names.index("panda_link7")
    np.testing.assert_allclose(scene._frames["panda_link7"].position, snap2.body_pos[i7],
                               atol=1e-7)


def test_light_meshes_stay_close_to_the_full_ones():
    """Every light link's vertices lie near the full mesh's surface and its bounding box is the
    full one's to within a cell: the arm keeps its shape and reach as drawn."""
    full = {v.link: v for v in panda_visuals()}
    for v in light_panda_visuals():
        src = np.concatenate([p.vertices for p in glb_parts(full[v.link].glb)])
        out = np.concatenate([p.vertices for p in glb_parts(v.glb)])
        np.testing.assert_allclose(out.min(0), src.min(0), atol=SOFTWARE_CELL_M)
        np.testing.assert_allclose(out.max(0), src.max(0), atol=SOFTWARE_CELL_M)
        # each light vertex within ~a cell of some source vertex (sampled)
        rng = np.random.default_rng(0)
        pick = out[rng.choice(len(out), size=min(200, len(out)), replace=False)]
        dist = np.sqrt(((pick[:, None, :] - src[None, :, :]) ** 2).sum(-1)).min(1)
        assert dist.max() < 1.5 * SOFTWARE_CELL_M, v.link


def _cube(n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A unit cube's surface, each face an n x n grid of quads (outward winding)."""
    import trimesh

    m = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    for _ in range(int(np.log2(n))):
        m = m.subdivide()
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


def test_cluster_decimation_of_a_cube_keeps_its_corners_and_winding():
    v, f = _cube(16)
    dv, df = cluster_decimate(v, f, 0.2)
    assert 0 < len(df) < len(f) / 4
    # quadric placement keeps the corners and the faces (to the regularisation's pull toward
    # the cluster mean, 1e-3 of the quadric: < 1e-3 of a cell here); a plain mean would cut
    # each corner by ~a third of a cell
    tol = 1e-3 * 0.2
    np.testing.assert_allclose(dv.min(0), -0.5, atol=tol)
    np.testing.assert_allclose(dv.max(0), 0.5, atol=tol)
    assert np.all(np.isclose(np.abs(dv).max(1), 0.5, atol=tol))  # every vertex on the surface
    n = np.cross(dv[df[:, 1]] - dv[df[:, 0]], dv[df[:, 2]] - dv[df[:, 0]])
    assert np.all(np.einsum("ij,ij->i", n, dv[df].mean(1)) > 0)  # all still facing outward
    assert len(np.unique(np.sort(df, axis=1), axis=0)) == len(df)  # no repeated triangle
    assert np.all((df[:, 0] != df[:, 1]) & (df[:, 1] != df[:, 2]) & (df[:, 0] != df[:, 2]))


def test_crease_normals_split_a_cubes_edges_and_smooth_a_sphere():
    v, f = _cube(4)
    v2, f2, n2, src = crease_normals(v, f, CREASE_DEG)
    # on a cube every normal is one of the six face normals
    axes = np.abs(n2).max(1)
    np.testing.assert_allclose(axes, 1.0, atol=1e-9)
    np.testing.assert_allclose(v2, v[src])
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=3)
    sv, sf = np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)
    v3, f3, n3, _ = crease_normals(sv, sf, CREASE_DEG)
    assert len(v3) == len(sv)  # smooth: no vertex split
    np.testing.assert_allclose(np.einsum("ij,ij->i", n3, v3 / np.linalg.norm(v3, axis=1)[:, None]),
                               1.0, atol=0.01)  # normals ≈ radial


def test_light_glb_keeps_colours_and_is_matte():
    import trimesh

    v, f = _cube(8)
    parts = [Part(v, f, (230, 235, 237, 255)), Part(v + [2.0, 0.0, 0.0], f, (64, 64, 64, 255))]
    lm = light_glb(parts, cell=0.2)
    assert lm.full_triangles == 2 * len(f) and 0 < lm.triangles < lm.full_triangles
    scene = trimesh.load(io.BytesIO(lm.glb), file_type="glb", force="scene")
    (geom,) = scene.geometry.values()  # one mesh: one draw call
    cols = np.asarray(geom.visual.vertex_attributes["color"])[:, :3]  # COLOR_0
    left = np.asarray(geom.vertices)[:, 0] < 1.0
    assert np.all(cols[left] == (230, 235, 237)) and np.all(cols[~left] == (64, 64, 64))
    import json
    import struct

    n = struct.unpack_from("<I", lm.glb, 12)[0]
    tree = json.loads(lm.glb[20:20 + n])
    pbr = tree["materials"][0]["pbrMetallicRoughness"]
    assert pbr["metallicFactor"] == 0.0 and pbr["roughnessFactor"] == 1.0  # not glTF's metal
    assert all(p.get("material") == 0 for m in tree["meshes"] for p in m["primitives"])


@pytest.mark.parametrize("cell", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_cell_is_refused_by_name(cell):
    v, f = _cube(2)
    with pytest.raises(ValueError, match="cell"):
        cluster_decimate(v, f, cell)


def test_bad_shapes_are_refused_by_name():
    with pytest.raises(ValueError, match="vertices must be"):
        cluster_decimate(np.zeros((4, 2)), np.zeros((1, 3), np.int64), 0.1)


def test_the_3d_mode_draws_over_the_light_scene(viser_client):  # noqa: F811
    """A software client in the 3-D field mode: the light Panda and the field's surfaces about
    the TCP, as on a GPU client."""
    from app.session.trial_engine import LAYOUT_3D

    client, _ = viser_client
    engine = TrialEngine("IAGF-SA", policy="analytic", seed=0, layout=LAYOUT_3D, dims=3)
    lease = LeasedCommand(u=(0.0, 0.0, 0.0), grasp=False, live=True, reason="live", seq=0,
                          t_client=0.0, expired_at=None)
    scene = SceneView(client, model=engine.model, flags=OverlayFlags())
    scene.build(engine.observe(method=engine.method, lease=lease))
    assert scene.use_software_lighting()
    d = engine.trial.goal_positions["B"] - engine.arm.position
    for _ in range(500):
        engine.command(0.08 * d / np.linalg.norm(d), False)
        engine.tick()
    s = engine.observe(method=engine.method, lease=lease)
    scene.update(s)
    out = scene.describe()
    assert out["dims"] == 3 and out["surface"]["fused"]["visible"]
    np.testing.assert_allclose(out["overlay_xyz"], s.x, atol=1e-9)
    light = {v.link: v.triangles for v in light_panda_visuals()}
    assert out["arm_triangles"] == {k: light[k] for k in out["arm_triangles"]}
