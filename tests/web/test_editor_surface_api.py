"""The editor's direct-manipulation API on the demo avatar (made by code: runs without
../shared), against a real `tsuya serve`: aiming at a pixel (tsuya.aim on the page's
built scene), a drag on the model solved and drawn in one request, a pinned layer's
offset, the frame's map (the mask overlay, the mask's centre as seen), a piece's region,
a texture swapped in place (the saved scene holds only the textures in use, under their
own names) and pose, expressions and gaze in the saved scene."""

from __future__ import annotations

import base64
import io
import json
import zipfile

import numpy as np
import pytest
from PIL import Image

from tests.web.test_editor_api import page_state, render


@pytest.fixture(scope="module")
def avatar(client):
    r = client.post("/ui/api/scenes/demo", params={"which": "avatar_vrm0"})
    assert r.status_code == 201, r.text
    return r.json()


def post(client, sc, what, **body):
    r = client.post(f"/ui/api/scenes/{sc['id']}/{what}", json=body)
    assert r.status_code == 200, r.text
    return r.json()


def cells(m: dict, name: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(m[name]), dtype).reshape(m["h"], m["w"])


def test_the_map_shows_the_mask_and_its_centre(client, avatar):
    st = page_state(avatar)  # eye_l: its part EyeL_1
    m = post(client, avatar, "map", state=st, layer=1)
    assert (m["w"], m["h"], m["step"]) == (64, 64, 2)  # 128 px: cells of 2 px
    mask, piece = cells(m, "mask", np.uint8) > 0, cells(m, "piece", "<i4")
    parts = {p["id"]: p["part"] for p in avatar["mesh_info"]["pieces"]}
    assert mask.sum() == m["cells"] > 3
    assert {parts[int(p)] for p in piece[mask]} == {"EyeL_1"}  # the mask, as seen
    u = cells(m, "u", "<f4")
    assert np.isfinite(u[mask]).all() and np.isnan(u[~mask]).all()
    c = m["centre"]  # the mask's centre as seen: on the mask, near its cells' centroid
    ys, xs = np.nonzero(mask)
    centroid = ((xs.mean() + 0.5) * 2, (ys.mean() + 0.5) * 2)
    assert np.hypot(c["pixel"][0] - centroid[0], c["pixel"][1] - centroid[1]) < 4, c
    assert c["seen"] and parts[c["piece"]] == "EyeL_1"


def test_aim_puts_the_highlight_on_the_pixel_and_a_drag_is_drawn_there(client, avatar):
    st = page_state(avatar)
    m = post(client, avatar, "map", state=st, layer=1)
    x, y = m["centre"]["pixel"]
    a = post(client, avatar, "aim", state=st, layer=1, x=x, y=y)
    assert a["pixel"] == pytest.approx([x, y], abs=1e-3) and a["seen"]
    assert a["u"] == pytest.approx(m["centre"]["u"], abs=1e-6)
    # a drag on the model: the render solves the pixel and draws the layer there
    dragged = st | {"override": {"layer": 1, "pixel": [x, y]}}
    _, info = render(client, avatar, dragged)
    (solved,) = info["aims"]
    assert solved["layer"] == 1 and solved["u"] == pytest.approx(a["u"], abs=1e-9)
    assert info["positions"][1] == pytest.approx([a["u"], a["v"]], abs=1e-6)
    # off the mask: named, and the drag keeps the u, v it had
    r = client.post(
        f"/ui/api/scenes/{avatar['id']}/aim", json={"state": st, "layer": 1, "x": 2, "y": 2}
    )
    assert r.status_code == 422 and r.json()["field"] == "x", r.text
    _, info = render(client, avatar, st | {"override": {"layer": 1, "pixel": [2, 2], "u": 0.3}})
    assert "error" in info["aims"][0] and info["positions"][1][0] == pytest.approx(0.3)


def test_a_pinned_layer_is_drawn_at_its_pin(client, avatar):
    st = page_state(avatar)
    m = post(client, avatar, "map", state=st, layer=1)
    x, y = m["centre"]["pixel"]
    a = post(client, avatar, "aim", state=st, layer=1, x=x, y=y)
    st["layers"][1]["pin"] = {"point": a["point"], "piece": a["piece"]}
    _, info = render(client, avatar, st)
    assert info["pins"][1]["pixel"] == pytest.approx([x, y], abs=1e-3)
    assert info["positions"][1] == pytest.approx([a["u"], a["v"]], abs=1e-6)
    # at another view the pin follows the point: its pixel is the point's projection
    turned = st | {"view": {"rx": -5, "ry": 20}}
    _, info2 = render(client, avatar, turned)
    assert info2["pins"][1]["pixel"] != pytest.approx([x, y], abs=1.0)
    # a drag on a pinned layer becomes an offset from the pin
    dx = post(client, avatar, "aim", state=st, layer=1, x=x + 2, y=y)
    assert dx["offset"] is not None and abs(dx["offset"][0]) > 0
    _, info3 = render(client, avatar, st | {"override": {"layer": 1, "pixel": [x + 2, y]}})
    assert info3["positions"][1] == pytest.approx([dx["u"], dx["v"]], abs=1e-6)


def test_region_is_a_split_of_the_piece_under_the_pixel(client, avatar):
    st = page_state(avatar)
    m = post(client, avatar, "map", state=st, layer=0)
    piece = cells(m, "piece", "<i4")
    ys, xs = np.nonzero(piece >= 0)
    x, y = (xs[len(xs) // 2] + 0.5) * 2, (ys[len(ys) // 2] + 0.5) * 2
    p = post(client, avatar, "pick", state=st, x=x, y=y)
    r = post(client, avatar, "region", state=st, x=x, y=y, by="uv")
    assert r["piece"] == p["piece"] and r["by"] == "uv" and r["regions"] >= 1
    assert 0 < r["count"] == len(r["faces"]) <= p["faces"]
    # the region is a mask entry the renderer takes
    st["layers"][0]["mask"] = {
        "regions": [{"piece": r["piece"], "by": "uv", "region": r["region"]}]
    }
    render(client, avatar, st)


def test_a_texture_swapped_in_place_keeps_the_mask_and_saves_under_its_name(
    client, avatar, tmp_path
):
    img = io.BytesIO()
    Image.new("RGBA", (64, 32), (255, 255, 255, 255)).save(img, "PNG")
    r = client.post(
        f"/ui/api/scenes/{avatar['id']}/textures",
        files={"texture": ("my star.png", img.getvalue())},
    )
    assert r.status_code == 201, r.text
    tex = r.json()["texture"]
    assert r.json()["scene"]["textures"][tex] == {"name": "my star.png", "size": [64, 32]}
    st = page_state(avatar)
    before, _ = render(client, avatar, st)
    for lay in st["layers"]:  # every layer takes the new texture; the masks stay
        lay["texture"] = tex
    after, _ = render(client, avatar, st)
    assert np.abs(after.astype(int) - before.astype(int)).max() > 10
    seq = {"kind": "turntable", "frames": 2, "start": 0, "degrees": 10}
    r = client.post(
        f"/ui/api/scenes/{avatar['id']}/save", json={"state": st, "sequence": seq, "name": "sw"}
    )
    assert r.status_code == 200, r.text
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:
        assets = sorted(n for n in z.namelist() if "/assets/" in n)
        job = json.loads(z.read("sw/job.json"))
    assert assets == ["sw/assets/avatar_vrm0.vrm", "sw/assets/my_star.png"]  # only those in use
    assert [h["texture"] for h in job["highlights"]] == ["assets/my_star.png"] * 3
    assert [h.get("mask") for h in job["highlights"]] == [lay["mask"] for lay in avatar["layers"]]
    st["layers"][0]["texture"] = "nope.png"
    r = client.post(f"/ui/api/scenes/{avatar['id']}/render", json=st)
    assert r.status_code == 422 and r.json()["field"] == "hair_band.texture", r.text


def test_pose_expressions_and_gaze_are_in_the_saved_scene(client, avatar, tmp_path):
    av = avatar["mesh_info"]["avatar"]
    assert av["skinned"] and "blink" in av["expressions"]
    st = page_state(avatar, camera={"frame": "full", "distance": "auto", "target": "auto"})
    rest, _ = render(client, avatar, st)
    posed = st | {"pose": "a", "expressions": {"blink": 1.0}, "look_at": {"yaw": 20, "pitch": 0}}
    a, _ = render(client, avatar, posed)
    assert (np.abs(a.astype(int) - rest.astype(int)).max(axis=2) > 30).mean() > 0.01
    seq = {"kind": "turntable", "frames": 2, "start": 0, "degrees": 10}
    r = client.post(
        f"/ui/api/scenes/{avatar['id']}/save", json={"state": posed, "sequence": seq, "name": "p"}
    )
    assert r.status_code == 200, r.text
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:
        job = json.loads(z.read("p/job.json"))
    assert job["pose"] == "a" and job["expressions"] == {"blink": 1.0}
    assert job["look_at"] == {"yaw": 20, "pitch": 0}
    r = client.post(
        f"/ui/api/scenes/{avatar['id']}/save", json={"state": st, "sequence": seq, "name": "q"}
    )
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:
        job = json.loads(z.read("q/job.json"))
    assert not {"pose", "expressions", "look_at"} & set(job)  # unposed: as before
    bad = st | {"expressions": {"nope": 1.0}}
    r = client.post(f"/ui/api/scenes/{avatar['id']}/render", json=bad)
    assert r.status_code == 422 and "expressions" in r.json()["field"], r.text
